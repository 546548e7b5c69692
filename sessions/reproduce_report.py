"""The ``shadowpsr reproduce`` report: Markdown and per-pair error figures (matplotlib, Agg).

Every file is written to a temporary name in the output folder and moved into place at the
end, so an interrupted run leaves no half-written file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sessions.files import save_figure, write_atomically
from sessions.pair_model import bayes_error_rate
from sessions.reproduce import CLEARLY_ABOVE, NEAR_FLOOR, ReproduceResult, moving_average, summary_rows

PAPER_KEPT = (8, 11, 13, 14, 13, 10)
PAPER_IN_ALL = ("[0 0][1 0]", "[0 0][0 1]")
PAPER_IN_ALL_BUT_ONE = ("[1 0][0 0]", "[1 1][1 0]", "[1 1][0 0]")
CURVES = (  # predictor, label, style, colour
    ("psr", "PSR", "-", "tab:blue"),
    ("paper_psr", "paper's PSR (length 2)", "-", "tab:grey"),
    ("naive", "naive", "--", "tab:red"),
    ("order1", "order-1 Markov", "-.", "tab:green"),
    ("order2", "order-2 Markov", ":", "tab:purple"),
    ("floor", "Bayes floor", ":", "black"),
)


def _psr_name(result: ReproduceResult) -> str:
    cfg = result.config
    if cfg.psr_learner == "gradient":
        return "paper's gradient PSR" + (" (paper-exact)" if cfg.paper_exact else "")
    if cfg.learner == "shuffled":
        return "suffix-history PSR fed SHUFFLED actions (a broken learner)"
    return "suffix-history PSR"


def plot_errors(result: ReproduceResult, max_length: int, path: Path) -> None:
    """One panel per pair: the moving error over the last ``window`` steps of every predictor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = result.runs[max_length]
    window = result.config.window
    columns = 3 if len(runs) > 2 else len(runs)
    rows = int(np.ceil(len(runs) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 2.9 * rows), squeeze=False, sharey=True)
    for ax, run in zip(axes.flat, runs):
        steps = np.arange(1, run.psr_errors.size + 1)
        for name, label, style, colour in CURVES:
            if name in run.errors:
                width = 1.6 if name == "psr" else 1.0
                ax.plot(steps, moving_average(run.errors[name], window), style, color=colour, lw=width, label=label)
        ax.axvline(run.discovery_step, color="grey", lw=1.0)
        name = f"pair {run.pair_index}" if run.parameters is not None else Path(run.source).name
        dimension = "" if run.linear_dimension is None else f", linear dim. {run.linear_dimension}"
        ax.set_title(f"{name}: {len(run.kept_tests)}/{run.n_initial_tests} tests kept{dimension}", fontsize=8)
        ax.set_xlabel("time step", fontsize=8)
        ax.set_ylim(0, 0.6)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel(f"error per step\n(last {window} steps)", fontsize=8)
    for ax in list(axes.flat)[len(runs) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6, loc="upper right")
    kind = "recorded streams" if result.config.csv_paths else "SIMULATED human-human pairs"
    fig.suptitle(f"{_psr_name(result)} on {kind}, tests of length <= {max_length} (vertical line: half-way)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)


def _number(value: object, spec: str) -> str:
    """``value`` formatted, or "-" where it is not known (None or NaN)."""
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return "-"
    return format(value, spec)


def _source_lines(result: ReproduceResult) -> list[str]:
    cfg = result.config
    if cfg.csv_paths:
        return [f"RECORDED DATA: {', '.join(cfg.csv_paths)} (no generating model, so no Bayes floor).", ""]
    if cfg.model == "memory":
        text = (f"SIMULATED DATA: {cfg.n_pairs} pairs with memory (sessions.pair_memory: minimum holds, turn-taking, "
                f"reaction delays, gesture preferences, recogniser errors; habits drawn per pair), {cfg.steps} steps "
                f"each, seed {cfg.seed} (pair i: seed {1000 * cfg.seed} + i).")
    else:
        text = (f"SIMULATED DATA: {cfg.n_pairs} pairs drawn from the Fig. 2 two-state model (parameters vary per pair), "
                f"{cfg.steps} steps each, seed {cfg.seed}"
                + (f", each behaviour misread by the recogniser with probability {cfg.misread:g}." if cfg.misread else "."))
    return [text, ""]


def _parameter_lines(result: ReproduceResult) -> list[str]:
    cfg = result.config
    runs = result.runs[next(iter(result.runs))]
    if cfg.csv_paths:
        return ["| pair | file | steps |", "|---|---|---|"] + [
            f"| {run.pair_index} | {run.source} | {run.psr_errors.size} |" for run in runs]
    if cfg.model == "memory":
        lines = ["Habits per pair (player 1, player 2; docs/sessions-loop.md):", "",
                 "| pair | min hold [steps] | lead hazard | turn-taking | reaction delay [steps] | follow at first chance | "
                 "patience [steps] | give up | misread (mean) |", "|---|---|---|---|---|---|---|---|---|"]
        for run in runs:
            p = run.parameters
            lines.append(
                f"| {run.pair_index} | {p.min_hold[0]}, {p.min_hold[1]} | {p.lead[0]:.2f}, {p.lead[1]:.2f} | {p.turn_taking:.2f} | "
                f"{p.reaction_delay[0]}, {p.reaction_delay[1]} | {p.follow[0]:.2f}, {p.follow[1]:.2f} | "
                f"{p.patience[0]}, {p.patience[1]} | {p.give_up[0]:.2f}, {p.give_up[1]:.2f} | {np.mean(p.misread):.3f} |")
        return lines
    lines = ["Pair parameters (Fig. 2; leave/copy are player 1's policy):", "",
             "| pair | leave_match | copy_partner | alpha | beta | delta | epsilon | expected Bayes error |",
             "|---|---|---|---|---|---|---|---|"]
    for run in runs:
        p = run.parameters
        expected = "-" if cfg.misread else f"{bayes_error_rate(p):.3f}"
        lines.append(f"| {run.pair_index} | {p.leave_match:.3f} | {p.copy_partner:.3f} | {p.alpha:.3f} | {p.beta:.3f} | "
                     f"{p.delta:.3f} | {p.epsilon:.3f} | {expected} |")
    return lines


def _table_lines(result: ReproduceResult, max_length: int) -> list[str]:
    rows = summary_rows(result, max_length)
    cfg = result.config
    gradient = cfg.psr_learner == "gradient"
    lines = [
        "| pair | PSR | naive | order-1 | order-2 | floor | PSR - floor | order-1 - floor (McNemar p) | paper's PSR | "
        "tests kept / candidates | linear dimension |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        paper = row["psr"] if gradient else row["paper_psr"]
        lines.append(
            f"| {row['pair']} | {row['psr']:.3f} | {row['naive']:.3f} | {row['order1']:.3f} | {row['order2']:.3f} | "
            f"{_number(row['floor'], '.3f')} | {_number(row['psr'] - row['floor'], '+.3f')} | "
            f"{_number(row['order1'] - row['floor'], '+.3f')} ({_number(row['order1_vs_floor_p'], '.2g')}) | {paper:.3f} | "
            f"{row['kept']} / {row['initial']} | {_number(row['linear_dimension'], 'd')} |")
    n = len(rows)
    floor_known = not cfg.csv_paths
    lines += [
        "",
        f"- PSR below the naive predictor in {sum(r['below_naive'] for r in rows)} of {n} pairs (paper: all 6; goal: all).",
        f"- PSR below the order-1 Markov predictor in {sum(r['below_order1'] for r in rows)} of {n} (goal: at least 4 of 6).",
    ]
    if floor_known:
        lines += [
            f"- PSR within {NEAR_FLOOR} of the Bayes floor in {sum(r['near_floor'] for r in rows)} of {n} (goal: all).",
            f"- Order-1 clearly above the floor (by >= {CLEARLY_ABOVE} and McNemar p < 0.05) in "
            f"{sum(r['order1_clearly_above'] for r in rows)} of {n} (goal: at least 4 of 6: the pairs need memory).",
        ]
    else:
        lines.append("- No Bayes floor: the generating model of recorded data is unknown.")
    kept = ", ".join(str(r["kept"]) for r in rows)
    lines.append(f"- Tests kept: {kept} of {rows[0]['initial']}"
                 + (f" (paper, length <= 2: {', '.join(map(str, PAPER_KEPT))} of 20)." if gradient and max_length == 2 else "."))
    if gradient:
        significant = sum(r["discovery_p"] < 0.05 for r in rows)
        lines += [
            f"- Discovery changed the second-half error significantly (McNemar p < 0.05) in {significant} of {n} pairs "
            "(paper: no significant change).",
            f"- Kept in all pairs: {', '.join(result.kept_in_all(max_length)) or 'none'}"
            + (f" (paper: {', '.join(PAPER_IN_ALL)})." if max_length == 2 else "."),
            f"- Kept in all but one: "
            f"{', '.join(t for t in result.kept_in_all(max_length, 1) if t not in result.kept_in_all(max_length)) or 'none'}"
            + (f" (paper: {', '.join(PAPER_IN_ALL_BUT_ONE)})." if max_length == 2 else "."),
        ]
    return lines


def report_markdown(result: ReproduceResult, figure_names: dict[int, str]) -> str:
    """The report text: sources, parameters, one table per maximum length, verdicts."""
    cfg = result.config
    if cfg.psr_learner == "gradient":
        learner = (f"the paper's gradient PSR (III-C: uniform start, rate 10 / (100 + t), probabilities in [1e-4, 1]) over "
                   f"all tests up to the length of each table, discovery ({cfg.discovery_method}) at {cfg.discover_at:.0%}"
                   + ("; paper-exact: Pr(o_t) is the clipped p^T m_ao, not renormalised." if cfg.paper_exact else "."))
    else:
        learner = (f"the {_psr_name(result)} (psr.suffix: candidate tests up to length 2, suffix histories and core tests "
                   "chosen from the data as it arrives, refitted every 50 steps).")
    lines = [
        "# Paper section III reproduced" + (" on recorded behaviour streams" if cfg.csv_paths else " on simulated human-human pairs"),
        "",
        *_source_lines(result),
        f"PSR: {learner} Every predictor runs online; errors are 0/1 (1 when Pr(o_t) <= 0.5), means over the second "
        f"half. Order-k: counts of o after the last k pairs and the action (psr.markov). Floor: the exact filter of the "
        f"generating model. Run time {result.seconds:.1f} s.",
        "",
    ]
    if not cfg.csv_paths and cfg.model == "memory":
        lines += ["The linear dimension is the numerical rank of the pair's system-dynamics matrix over sequences of "
                  "pairs (sessions.pair_memory; relative tolerance 1e-9): recogniser errors on top of hidden counters "
                  "make it large, and only its strongest directions are above sampling noise in 10^3 steps.", ""]
    lines += _parameter_lines(result)
    for max_length in result.runs:
        lines += ["", f"## Initial / candidate tests: all tests of length <= {max_length}", "",
                  f"![errors, length <= {max_length}]({figure_names[max_length]})", "", *_table_lines(result, max_length)]
    lines += ["", "Kept core tests per pair:", ""]
    for max_length, runs in result.runs.items():
        for run in runs:
            extra = "".join(f", {k} {v}" for k, v in run.notes.items())
            lines.append(f"- length <= {max_length}, pair {run.pair_index}{extra}: {' '.join(run.kept_tests)}")
    return "\n".join(lines) + "\n"


def write_report(result: ReproduceResult, out_dir: Path) -> Path:
    """Write report.md and one errors_length<k>.png per table; returns the report path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    names = {k: f"errors_length{k}.png" for k in result.runs}
    for max_length, name in names.items():
        plot_errors(result, max_length, out_dir / name)
    report = out_dir / "report.md"
    write_atomically(report, report_markdown(result, names).encode("utf-8"))
    return report
