"""The study report: Table I, Table II, match rates and Fig. 3-style error plots, as Markdown
with PNG figures (matplotlib, Agg). Every file is written to a temporary name in the output
folder and moved into place at the end, so a failed run leaves no half-written report.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sessions.analysis import (
    RatingStats, Reanalysis, copy_rate, match_rate, naive_errors, phases_of, recorded_errors, running_average, second_half,
    PhaseTable2, phase_table2, table1,
)
from psr.exceptions import PSRError
from psr.table2 import ExtensionRow, Table2Inputs
from psr.sequences import format_test
from sessions.files import save_figure, write_atomically
from sessions.storage import Store, ensure_writable_dir

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PAPER_TABLE1 = {"imitate": {"q1": (4.57, 0.67, 0.82), "q2": (4.86, 0.40, 0.63)},
                "non-imitate": {"q1": (4.43, 3.29, 1.81), "q2": (3.86, 3.48, 1.86)}}
"""Paper Table I (7 real subjects): mean, variance, standard deviation."""


def _plt():  # matplotlib without a display
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def error_figure(title: str, panels: Sequence[tuple[str, dict[str, np.ndarray]]]) -> Figure:
    """Fig. 3 style: one panel per phase, running-average error per time-step of each predictor."""
    plt = _plt()
    figure, axes = plt.subplots(1, max(1, len(panels)), figsize=(5 * max(1, len(panels)), 3.2), squeeze=False)
    styles = {"PSR (online)": "-", "naive": "--"}
    for axis, (name, curves) in zip(axes[0], panels):
        for label, errors in curves.items():
            axis.plot(running_average(errors), styles.get(label, ":"), label=label)
        n = max((e.size for e in curves.values()), default=0)
        if n:
            axis.axvline(n // 2, color="grey", linewidth=0.8)
        axis.set_title(name)
        axis.set_xlabel("time-step")
        axis.set_ylabel("error per time-step")
        axis.set_ylim(0, 1)
        axis.legend(loc="upper right", fontsize=8)
    figure.suptitle(title)
    figure.tight_layout()
    return figure


def rates_figure(rates: dict[str, dict[str, float]]) -> Figure:
    """Match rate (robot did what the person did) per participant and phase."""
    plt = _plt()
    participants = sorted(rates)
    phases = sorted({p for r in rates.values() for p in r}, key=lambda n: (n != "imitate", n))
    figure, axis = plt.subplots(figsize=(max(5, 0.6 * len(participants) + 2), 3.2))
    width = 0.8 / max(1, len(phases))
    for i, phase in enumerate(phases):
        values = [rates[p].get(phase, np.nan) for p in participants]
        axis.bar(np.arange(len(participants)) + i * width, values, width, label=phase)
    axis.set_xticks(np.arange(len(participants)) + width * (len(phases) - 1) / 2, participants, rotation=45, fontsize=8)
    axis.set_ylabel("fraction of steps X_t = Y_t")
    axis.set_ylim(0, 1)
    axis.legend(fontsize=8)
    axis.set_title("Hypothesis 1: the robot matches in the imitate phase, differs in the non-imitate phase")
    figure.tight_layout()
    return figure


def _fmt_stats(stats: RatingStats) -> str:
    """mean / variance / sd (n); one answer has no spread: "n = 1", not a variance of 0."""
    if stats.n == 0:
        return "-"
    if stats.n == 1:
        return f"{stats.mean:.2f} / - / - (n = 1: no variance)"
    return f"{stats.mean:.2f} / {stats.variance:.2f} / {stats.std:.2f} (n = {stats.n})"


def _table2_cell(row: ExtensionRow, bold: bool) -> str:
    """A Table II cell: best test (pseudo-probability; marks), bold for the phase's most likely."""
    if row.status == "unseen":
        return "unseen"
    if not row.valid:
        return "no valid entry"
    marks = f", {len(row.invalid_tests)} marked" if row.invalid_tests else ""
    text = f"{format_test(row.best_test)} ({row.pseudo_probability:.2f}{marks})"
    return f"**{text}**" if bold else text


def _table2_line(participant: str, table: PhaseTable2) -> str:
    cells = " | ".join(_table2_cell(row, row is table.best) for row in table.rows)
    return f"| {participant} | {table.phase} | {cells} | {table.verdict} | {table.source} |"


def stored_final_learners(store: Store, session_id: str) -> tuple[dict[str, Table2Inputs], dict[str, str]]:
    """The session's final learner per phase (psr.table2.Table2Inputs), and why for each stored
    record that cannot be read (its Table II then falls back to the refit)."""
    finals: dict[str, Table2Inputs] = {}
    problems: dict[str, str] = {}
    for phase, record in store.final_learners(session_id).items():
        if isinstance(record, str):
            problems[phase] = record
            continue
        try:
            finals[phase] = Table2Inputs.from_dict(record)
        except PSRError as error:
            problems[phase] = str(error)
    return finals, problems


def _controller_name(config: dict[str, object]) -> str:
    return "paper-exact" if config.get("paper_exact") else "improved" if "paper_exact" in config else "improved (not stored)"


def _order_rule(config: dict[str, object]) -> str:
    if "phase_order_rule" in config:
        return str(config["phase_order_rule"])
    if "counterbalance" in config:  # sessions stored before the rule was: the old switch
        return "counterbalanced" if config["counterbalance"] else "paper"
    return "-"


def write_report(store: Store, out_dir: Path) -> Path:
    """Write report.md and its PNGs for every completed or interrupted session; returns report.md."""
    out_dir = ensure_writable_dir(Path(out_dir))
    sessions = [row for row in store.sessions() if row.status in ("completed", "interrupted")]
    surveys = [s for s in store.surveys() if s["session_id"] in {row.session_id for row in sessions}]
    lines = ["# shadowpsr study report", "",
             f"{len(sessions)} sessions ({sum(r.simulated for r in sessions)} with simulated participants) from "
             f"`{store.db_path}`. Simulated participants are reported separately from real ones everywhere.", ""]

    lines += ["## Table I: survey responses (mean / variance / standard deviation)", "",
              "Q1 \"The robot could recognize my actions\", Q2 \"The robot could understand my intent\" (1-6). "
              "Variance is the sample variance (n - 1).", ""]
    stats = table1(surveys)
    for group in ("real", "simulated"):
        lines += [f"**{group} participants**", "", "| phase | Q1 | Q2 |", "|---|---|---|"]
        if not stats[group]:
            lines.append("| (none) | - | - |")
        for phase, by_question in stats[group].items():
            lines.append(f"| {phase} | {_fmt_stats(by_question['q1'])} | {_fmt_stats(by_question['q2'])} |")
        lines.append("")
    lines += ["Paper (7 real subjects): imitate Q1 4.57 / 0.67 / 0.82, Q2 4.86 / 0.40 / 0.63; "
              "non-imitate Q1 4.43 / 3.29 / 1.81, Q2 3.86 / 3.48 / 1.86.", ""]

    lines += ["## Sessions", "",
              "Phase order as run and the rule that gave it (paper: imitate, then non-imitate for every subject; "
              "counterbalanced: reversed for even ordinals; reversed: for everyone); controller: Algorithm 1 with our "
              "interpretations ('improved') or as written ('paper-exact', docs/paper-departures.md).", "",
              "| participant | sim | session | status | phase order | order rule | controller |", "|---|---|---|---|---|---|---|"]
    for row in sessions:
        order = " then ".join(str(p.get("name", "?")) for p in row.config.get("phases", []) if isinstance(p, dict)) or "-"
        lines.append(f"| {row.participant_id} | {'yes' if row.simulated else 'no'} | {row.session_id} | {row.status} | {order} | "
                     f"{_order_rule(row.config)} | {_controller_name(row.config)} |")
    lines.append("")
    lines += ["## Imitation: how often the robot did what the person did", "",
              "Match rate = fraction of steps with X_t = Y_t (O_t = 0); copy rate = fraction with A_t = 0.", "",
              "| participant | sim | session | phase | steps | match rate | copy rate | PSR error (2nd half) | naive error (2nd half) |",
              "|---|---|---|---|---|---|---|---|---|"]
    rates: dict[str, dict[str, float]] = {}
    by_phase: dict[tuple[bool, str], list[float]] = {}
    table2_lines = ["## Table II: most likely test after each extension prefix", "",
                    "Pr(q | ao) = sum m_aoq / sum m_ao at the empty history (IV-C); entries with a NaN or negative value "
                    "or a non-positive denominator are marked and never chosen, prefixes that never occurred are 'unseen'. "
                    "Bold: the phase's most likely sequence, the row maximising freq(prefix) x min(1, Pr(q | ao)) "
                    "(bounded, so rare prefixes cannot win). Verdict 'ideal': that sequence is a run of [0 0] in the "
                    "imitate phase, of [1 1] in the non-imitate phase (docs/paper-departures.md). Source 'final learner': "
                    "the robot's own learner as the phase ended (IV-C), stored with the session; 'refit': for phases "
                    "recorded before the final learner was stored (or whose record cannot be read), the paper's learner "
                    "re-run over the stored steps (discovery half-way), a counterfactual.", "",
                    "| participant | phase | [0 0] | [0 1] | [1 0] | [1 1] | verdict | source |",
                    "|---|---|---|---|---|---|---|---|"]
    figures: list[str] = []
    verdicts: list[str] = []  # per phase run: the Table II verdict (IV-C)
    refits: list[str] = []  # phases whose Table II is a refit, and why
    for row in sessions:
        steps = store.steps(row.session_id)
        finals, problems = stored_final_learners(store, row.session_id)
        panels = []
        for phase, phase_steps in phases_of(steps).items():
            rate = match_rate(phase_steps)
            rates.setdefault(row.participant_id, {})[phase] = rate
            by_phase.setdefault((row.simulated, phase), []).append(rate)
            psr_e, naive_e = recorded_errors(phase_steps), naive_errors(phase_steps)
            lines.append(f"| {row.participant_id} | {'yes' if row.simulated else 'no'} | {row.session_id} | {phase} | "
                         f"{len(phase_steps)} | {rate:.3f} | {copy_rate(phase_steps):.3f} | {second_half(psr_e):.3f} | "
                         f"{second_half(naive_e):.3f} |")
            panels.append((f"{phase} ({len(phase_steps)} steps)", {"PSR (online)": psr_e, "naive": naive_e}))
            table = phase_table2(phase, [(s.action, s.observation) for s in phase_steps], final=finals.get(phase))
            if table.source != "final learner":
                why = problems.get(phase, "recorded before the final learner was stored")
                refits.append(f"{row.participant_id} {phase} ({row.session_id}): {why}")
            verdicts.append(table.verdict)
            table2_lines.append(_table2_line(row.participant_id, table))
        if panels:
            name = f"errors-{row.session_id}.png"
            save_figure(error_figure(f"{row.participant_id}: online prediction error (Fig. 3 style)", panels), out_dir / name, dpi=80, private=True)
            figures.append(name)
    lines.append("")
    for (simulated, phase), values in sorted(by_phase.items(), key=lambda kv: (kv[0][0], kv[0][1] != "imitate")):
        lines.append(f"- {'simulated' if simulated else 'real'} participants, {phase}: mean match rate "
                     f"{np.mean(values):.3f} (sd {np.std(values):.3f}, n={len(values)})")
    if rates:
        save_figure(rates_figure(rates), out_dir / "match-rates.png", dpi=80, private=True)
        lines += ["", "![match rates](match-rates.png)"]
    table2_lines += ["", f"Ideal (paper: subjects 1, 2, 4, 5 of 7 in both phases): {verdicts.count('ideal')} of "
                         f"{len(verdicts)} phases."]
    if refits:
        table2_lines += ["", f"Refit instead of the robot's final learner ({len(refits)} phases):", "",
                         *[f"- {item}" for item in refits]]
    lines += ["", *table2_lines, "", "## Online prediction error per session (Fig. 3 style)", "",
              "Running average of the 0/1 error per time-step; solid: the robot's PSR as it ran, dashed: the naive "
              "predictor (O_t = O_{t-1}); the vertical line marks the half-way point.", ""]
    lines += [f"![{name}]({name})" for name in figures]
    report = out_dir / "report.md"
    write_atomically(report, ("\n".join(lines) + "\n").encode("utf-8"), private=True)
    return report


def write_reanalysis(out_dir: Path, session_id: str, learner: str, results: Sequence[Reanalysis]) -> Path:
    """Markdown and a Fig. 3-style plot of a counterfactual re-run (``shadowpsr reanalyze --out``)."""
    out_dir = ensure_writable_dir(Path(out_dir))
    name = f"reanalysis-{session_id}-{learner}.png"
    panels = [(r.phase, {"PSR (online)": r.recorded, f"{learner} (re-run)": r.rerun, "naive": r.naive}) for r in results]
    save_figure(error_figure(f"{session_id}: {learner} over the recorded a/o stream", panels), out_dir / name, dpi=80, private=True)
    lines = [f"# Counterfactual: {learner} over session {session_id}", "",
             "| phase | steps | recorded PSR | re-run | naive |", "|---|---|---|---|---|"]
    lines += [f"| {r.phase} | {r.n_steps} | {r.recorded_error:.3f} | {r.rerun_error:.3f} | {r.naive_error:.3f} |" for r in results]
    lines += ["", "Second-half mean 0/1 errors.", "", f"![errors]({name})"]
    path = out_dir / f"reanalysis-{session_id}-{learner}.md"
    write_atomically(path, ("\n".join(lines) + "\n").encode("utf-8"), private=True)
    return path
