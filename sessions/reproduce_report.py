"""The ``shadowpsr reproduce`` report: Markdown and Fig. 3 style PNG figures (matplotlib, Agg).

Every file is written to a temporary name in the output folder and moved into place at the
end, so an interrupted run leaves no half-written file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from psr.exact import linear_dimension
from sessions.files import save_figure, write_atomically
from sessions.pair_model import bayes_error_rate
from sessions.reproduce import ReproduceResult, running_average, summary_rows

PAPER_KEPT = (8, 11, 13, 14, 13, 10)
PAPER_IN_ALL = ("[0 0][1 0]", "[0 0][0 1]")
PAPER_IN_ALL_BUT_ONE = ("[1 0][0 0]", "[1 1][1 0]", "[1 1][0 0]")


def plot_fig3(result: ReproduceResult, max_length: int, path: Path) -> None:
    """One panel per pair: running-average error of PSR (solid), naive (dashed), floor (dotted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = result.runs[max_length]
    columns = 3 if len(runs) > 2 else len(runs)
    rows = int(np.ceil(len(runs) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(4.0 * columns, 2.8 * rows), squeeze=False, sharey=True)
    for ax, run in zip(axes.flat, runs):
        steps = np.arange(1, run.psr_errors.size + 1)
        ax.plot(steps, running_average(run.psr_errors), "-", color="tab:blue", lw=1.4, label="PSR")
        ax.plot(steps, running_average(run.naive_errors), "--", color="tab:red", lw=1.2, label="naive")
        if run.bayes_errors is not None:
            ax.plot(steps, running_average(run.bayes_errors), ":", color="black", lw=1.2, label="Bayes floor")
        ax.axvline(run.discovery_step, color="grey", lw=1.0)
        name = f"pair {run.pair_index}" if run.parameters is not None else Path(run.source).name
        ax.set_title(f"{name}: {len(run.kept_tests)}/{run.n_initial_tests} tests kept", fontsize=9)
        ax.set_xlabel("time step", fontsize=8)
        ax.set_ylim(0, 0.6)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("error per time step\n(running average)", fontsize=8)
    for ax in list(axes.flat)[len(runs) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, loc="upper right")
    kind = "recorded streams" if result.config.csv_paths else "simulated human-human pairs"
    fig.suptitle(
        f"Prediction error on {kind}, tests of length <= {max_length} (vertical line: discovery)"
        + ("" if result.config.csv_paths else " - simulated data"),
        fontsize=9,
    )
    fig.tight_layout()
    save_figure(fig, path, dpi=90)


def _number(value: float, spec: str) -> str:
    """``value`` formatted, or "-" where it is not known (NaN: no generating model)."""
    return "-" if np.isnan(value) else format(value, spec)


def report_markdown(result: ReproduceResult, figure_names: dict[int, str]) -> str:
    """The report text (tables per maximum length, comparison with the paper)."""
    cfg = result.config
    simulated = not cfg.csv_paths
    if simulated:
        source = (
            f"SIMULATED DATA: {cfg.n_pairs} pairs drawn from the Fig. 2 two-state model (parameters vary per pair), "
            f"{cfg.n_steps} steps each, seed {cfg.seed}"
            + (f", each behaviour misread by the recogniser with probability {cfg.misread:g}." if cfg.misread else ".")
        )
    else:
        source = f"RECORDED DATA: {', '.join(cfg.csv_paths)} (no generating model, so no Bayes floor)."
    lines = [
        "# Paper section III reproduced" + (" on simulated human-human pairs" if simulated else " on recorded behaviour streams"),
        "",
        f"{source} Discovery ({cfg.discovery_method}) at {cfg.discover_at:.0%} of each sequence. Errors are 0/1 "
        f"(1 when Pr(o_t) <= 0.5), online, means over the second half."
        + (" Floor: the Bayes filter of the generating model." if simulated else "")
        + f" Run time {result.seconds:.1f} s.",
        "",
    ]
    if simulated and cfg.misread:
        lines += [
            "Note: with misreads the Fig. 2 state is hidden; the floor is the exact filter over the true and "
            "recorded behaviours (sessions.pair_noise).",
            "",
        ]
    if simulated:
        lines += [
            "Note: with every Fig. 2 parameter << 1 the Bayes decision is O_t = A_t in both states, so the 0/1 floor "
            "is reached by any learner that has learnt Pr(o | a); the log-loss column shows how close the PSR's "
            "probabilities are to the generating model's."
            + (
                ""
                if cfg.misread
                else " The Fig. 2 system has linear dimension 2 (column below), so discovery may keep fewer core tests "
                "than the paper found on real pairs (try --misread 0.05: a recogniser's errors hide the state)."
            )
            + " The floor is optimal in expectation; on one finite stream a learner can land slightly below it.",
            "",
            "Pair parameters (Fig. 2; leave/copy are player 1's policy):",
            "",
            "| pair | leave_match | copy_partner | alpha | beta | delta | epsilon | linear dimension (psr.exact) | expected Bayes error |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for index, stream_run in enumerate(result.runs[cfg.max_lengths[0]]):
            p = stream_run.parameters
            assert p is not None  # a simulated pair knows its generating model
            rank = "-" if cfg.misread else str(linear_dimension(p.to_pomdp()).rank)  # misreads: no controlled POMDP
            expected = "-" if cfg.misread else f"{bayes_error_rate(p):.3f}"
            lines.append(
                f"| {index + 1} | {p.leave_match:.3f} | {p.copy_partner:.3f} | {p.alpha:.3f} | {p.beta:.3f} | {p.delta:.3f} | "
                f"{p.epsilon:.3f} | {rank} | {expected} |"
            )
    else:
        lines += ["| pair | file | steps |", "|---|---|---|"]
        for run in result.runs[cfg.max_lengths[0]]:
            lines.append(f"| {run.pair_index} | {run.source} | {run.psr_errors.size} |")
    for max_length in cfg.max_lengths:
        rows = summary_rows(result, max_length)
        lines += [
            "",
            f"## Initial core tests: all tests of length <= {max_length} ({rows[0]['initial']} tests)",
            "",
            f"![Fig. 3, length <= {max_length}]({figure_names[max_length]})",
            "",
            "| pair | PSR (2nd half) | naive | Bayes floor | PSR - floor | PSR without discovery | McNemar p | PSR (1st half) "
            "| log-loss PSR / floor [nats] | core tests kept |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for row in rows:
            lines.append(
                f"| {row['pair']} | {row['psr']:.3f} | {row['naive']:.3f} | {_number(row['floor'], '.3f')} | "
                f"{_number(row['psr'] - row['floor'], '+.3f')} | {row['psr_without_discovery']:.3f} | {row['discovery_p']:.2f} | "
                f"{row['psr_first_half']:.3f} | {row['psr_log_loss']:.3f} / {_number(row['floor_log_loss'], '.3f')} | "
                f"{row['kept']} / {row['initial']} |"
            )
        below = sum(row["psr"] < row["naive"] for row in rows)
        within = sum(row["psr"] - row["floor"] <= 0.02 for row in rows)  # NaN floors never count
        significant = sum(row["discovery_p"] < 0.05 for row in rows)
        lines += [
            "",
            f"- PSR below the naive predictor in {below} of {len(rows)} pairs (paper: all 6).",
            f"- PSR within 0.02 of the Bayes floor on the second half in {within} of {len(rows)} pairs (goal: all)."
            if simulated
            else "- No Bayes floor: the generating model of recorded data is unknown.",
            f"- Discovery changed the second-half error significantly (McNemar p < 0.05) in {significant} of {len(rows)} pairs "
            "(paper: no significant change).",
            f"- Core tests kept: {', '.join(str(row['kept']) for row in rows)} of {rows[0]['initial']}"
            + (f" (paper, length <= 2: {', '.join(map(str, PAPER_KEPT))} of 20)." if max_length == 2 else "."),
            f"- Kept in all pairs: {', '.join(result.kept_in_all(max_length)) or 'none'}"
            + (f" (paper: {', '.join(PAPER_IN_ALL)})." if max_length == 2 else "."),
            f"- Kept in all but one: {', '.join(t for t in result.kept_in_all(max_length, 1) if t not in result.kept_in_all(max_length)) or 'none'}"
            + (f" (paper: {', '.join(PAPER_IN_ALL_BUT_ONE)})." if max_length == 2 else "."),
        ]
    lines += ["", "Kept core tests per pair:", ""]
    for max_length in cfg.max_lengths:
        for run in result.runs[max_length]:
            lines.append(f"- length <= {max_length}, pair {run.pair_index}: {' '.join(run.kept_tests)}")
    return "\n".join(lines) + "\n"


def write_report(result: ReproduceResult, out_dir: Path) -> Path:
    """Write report.md and one fig3_length<k>.png per maximum length; returns the report path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    names = {k: f"fig3_length{k}.png" for k in result.config.max_lengths}
    for max_length, name in names.items():
        plot_fig3(result, max_length, out_dir / name)
    report = out_dir / "report.md"
    write_atomically(report, report_markdown(result, names).encode("utf-8"))
    return report
