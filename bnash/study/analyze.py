"""``bnash study analyze study=<name>``: what a within-subject study over agents found.

Reading order: the participants' values (:func:`measures`), then the statistics
(:func:`condition_summaries`, :func:`paired_tests`, :func:`order_effects`), then the report
(:func:`write_report`: ``analysis.json``, ``analysis.md`` and the figures) and MLflow
(:func:`log_analysis`: one parent run, a child run per participant), each a function of its own.

The unit of analysis is the participant. A participant's **return** in a condition is the mean of
the team's sparse return (20 per soup) over their counted games of it (each round's last finished
game, :mod:`bnash.study.export`); their **score on a Likert item** in a condition is the mean of
their answers to it after that condition's rounds. Practice rounds are left out. Statistics, all
from ``scipy.stats``:

- per condition: the mean and its standard error across participants (``sem``, ddof = 1);
- each pair of conditions, over the participants with a value in both: the paired t-test
  (``ttest_rel``) with Cohen's d_z = mean(d) / sd(d) of the per-participant differences d (Lakens
  2013, "Calculating and reporting effect sizes", Frontiers in Psychology 4:863), and Wilcoxon's
  signed-rank test (``wilcoxon``, two-sided, zero differences dropped) with the matched-pairs
  rank-biserial correlation r = (R+ - R-) / (R+ + R-) of the signed ranks (Kerby 2014, "The simple
  difference formula", Comprehensive Psychology 3); both with Benjamini-Hochberg adjusted p-values
  over the pairs of one measure (``false_discovery_control``);
- order effects: the return by position in the participant's order (a column of the Latin square),
  tested across positions over the participants with every position: Friedman's test
  (``friedmanchisquare``, with Kendall's W = chi2 / (N (k - 1))) for 3 or more conditions, and for
  2 Wilcoxon's signed-rank test of the first position against the second.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Any, Final

import numpy as np
from scipy import stats

from bnash import tracking
from bnash.plots import likert_diverging_png, paired_values_png
from bnash.study.design import order_row, williams_square
from bnash.study.export import StudyTables, collect, refuse_overwrite
from bnash.study.schema import StudyCommandConfig, StudyConfig, study_record
from bnash.tables import markdown_table

RETURN: Final = "return"  # the measure of the team's sparse return per game
ALPHA: Final = 0.05  # the level the report's "significant" column uses
_METRIC_UNSAFE: Final = re.compile(r"[^\w\-. /]")  # MLflow takes letters, digits, _ - . space and / in metric names


class StudyAnalysisError(ValueError):
    """Nothing to analyse (no games yet), in one line."""


@dataclass(frozen=True)
class Measure:
    """One measure of every participant in every condition.

    Attributes:
        name: ``"return"`` or a Likert question's id.
        values: ``(P, C)`` float, participant p's value in condition c (NaN: none).
    """

    name: str
    values: np.ndarray


@dataclass(frozen=True)
class StudyValues:
    """What the statistics rest on, from the study's tables.

    Attributes:
        participants: ``(P,)`` the participant indices with at least one counted game of a condition, sorted.
        returns: the return measure, ``(P, C)``.
        likert: one measure per Likert item of the study, ``(P, C)`` each.
        by_position: ``(P, C)`` participant p's mean return at position k of their order (NaN: none).
        likert_counts: ``{question: {condition: answers per scale point, low to high}}``.
    """

    participants: list[int]
    returns: Measure
    likert: list[Measure]
    by_position: np.ndarray
    likert_counts: dict[str, dict[str, list[int]]]


def measures(tables: StudyTables) -> StudyValues:
    """The per-participant means of the counted games and the Likert answers (module docstring).

    Raises:
        StudyAnalysisError: no counted game of any condition.
    """
    study = tables.study
    n = len(study.conditions)
    games = [g for g in tables.games if g["counted"] and not g["practice"]]
    participants = sorted({int(g["participant"]) for g in games})
    if not participants:
        raise StudyAnalysisError(f"study {study.name!r} has no finished games of its conditions yet"
                                 f" ({len(tables.sessions)} sessions, {len(tables.games)} games recorded): nothing to"
                                 " analyse")
    row = {p: i for i, p in enumerate(participants)}

    def mean_matrix(cells: Sequence[tuple[int, int, float]]) -> np.ndarray:
        total, count = np.zeros((len(participants), n)), np.zeros((len(participants), n))
        for p, c, value in cells:
            if p in row:
                total[row[p], c] += value
                count[row[p], c] += 1
        with np.errstate(invalid="ignore"):
            return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    returns = mean_matrix([(int(g["participant"]), int(g["condition_index"]), float(g["score"])) for g in games])
    by_position = mean_matrix([(int(g["participant"]), int(g["position"]), float(g["score"])) for g in games])
    likert, counts = [], {}
    labels = study.condition_labels
    for q in study.likert_questions:
        assert q.scale is not None
        answers = [a for a in tables.answers if a["question"] == q.id]
        likert.append(Measure(q.id, mean_matrix([(int(a["participant"]), int(a["condition_index"]), float(a["value"]))
                                                 for a in answers])))
        counts[q.id] = {label: [sum(1 for a in answers if a["condition_index"] == c and a["value"] == point)
                                for point in q.scale.points] for c, label in enumerate(labels)}
    return StudyValues(participants, Measure(RETURN, returns), likert, by_position, counts)


def condition_summaries(measure: Measure, labels: Sequence[str]) -> list[dict[str, Any]]:
    """Per condition: ``n`` participants with a value, their ``mean`` and its standard error ``se``
    (NaN for fewer than 2)."""
    out = []
    for c, label in enumerate(labels):
        col = measure.values[:, c][np.isfinite(measure.values[:, c])]
        out.append({"condition": label, "n": int(col.size), "mean": float(col.mean()) if col.size else math.nan,
                    "se": float(stats.sem(col)) if col.size > 1 else math.nan})
    return out


def rank_biserial(differences: np.ndarray) -> float:
    """The matched-pairs rank-biserial correlation of paired ``differences`` ``(N,)``: (R+ - R-) / (R+ + R-),
    R± the sums of the ranks of |d| (average ranks for ties) of the positive and negative d, zeros
    dropped as Wilcoxon's test drops them (Kerby 2014)."""
    d = differences[differences != 0]
    if d.size == 0:
        return math.nan
    ranks = stats.rankdata(np.abs(d))
    plus, minus = ranks[d > 0].sum(), ranks[d < 0].sum()
    return float((plus - minus) / (plus + minus))


def paired_test(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """Both paired tests of ``a`` against ``b`` (``(P,)`` each, NaN: missing), over the participants
    with both: ``n``, ``mean_difference`` (a - b), the t-test's ``t``, ``p_t``, ``ci95`` of the mean
    difference and ``d_z``; Wilcoxon's ``w``, ``p_wilcoxon`` and ``r_rank_biserial``. A test that
    cannot be made says why in ``skipped``."""
    both = np.isfinite(a) & np.isfinite(b)
    x, y = a[both], b[both]
    d = x - y
    out: dict[str, Any] = {"n": int(d.size), "mean_difference": float(d.mean()) if d.size else math.nan}
    if d.size < 2:
        return out | {"skipped": f"{d.size} participant(s) with both conditions: a paired test needs 2 or more"}
    if np.all(d == d[0]):
        return out | {"skipped": "every participant's difference is the same: the tests are undefined"}
    t = stats.ttest_rel(x, y)
    ci = t.confidence_interval(0.95)
    out |= {"t": float(t.statistic), "df": int(d.size - 1), "p_t": float(t.pvalue), "ci95": [float(ci.low), float(ci.high)],
            "d_z": float(d.mean() / d.std(ddof=1))}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # ties or zeros: scipy switches to the normal approximation
        w = stats.wilcoxon(x, y)
    return out | {"w": float(w.statistic), "p_wilcoxon": float(w.pvalue), "r_rank_biserial": rank_biserial(d)}


def paired_tests(measure: Measure, labels: Sequence[str]) -> list[dict[str, Any]]:
    """:func:`paired_test` for each pair of conditions (a before b in the study's order), with
    Benjamini-Hochberg adjusted ``p_t_bh`` and ``p_wilcoxon_bh`` over the pairs."""
    rows = [{"measure": measure.name, "a": labels[i], "b": labels[j], **paired_test(measure.values[:, i], measure.values[:, j])}
            for i, j in combinations(range(len(labels)), 2)]
    for key in ("p_t", "p_wilcoxon"):
        tested = [r for r in rows if key in r]
        if tested:
            adjusted = stats.false_discovery_control([r[key] for r in tested])
            for r, p in zip(tested, np.atleast_1d(adjusted), strict=True):
                r[f"{key}_bh"] = float(p)
    return rows


def order_effects(by_position: np.ndarray) -> dict[str, Any]:
    """The return by position (``by_position`` ``(P, k)``): per position ``n``, ``mean``, ``se``, and the
    test across positions over the participants with every position (module docstring)."""
    k = by_position.shape[1]
    positions = [{"position": i + 1, **{key: v for key, v in s.items() if key != "condition"}}
                 for i, s in enumerate(condition_summaries(Measure(RETURN, by_position), [str(i) for i in range(k)]))]
    full = by_position[np.all(np.isfinite(by_position), axis=1)]
    out: dict[str, Any] = {"positions": positions, "n": int(full.shape[0])}
    if k < 2:
        return out | {"test": "none", "skipped": "one condition: no order to compare"}
    if full.shape[0] < 2:
        return out | {"test": "none", "skipped": f"{full.shape[0]} participant(s) played every position: a test needs 2"}
    if k == 2:
        test = paired_test(full[:, 0], full[:, 1])
        kept: dict[str, Any] = {key: test[key] for key in ("w", "p_wilcoxon", "r_rank_biserial", "skipped") if key in test}
        return out | {"test": "Wilcoxon signed-rank, position 1 vs 2"} | kept
    friedman = stats.friedmanchisquare(*full.T)
    return out | {"test": f"Friedman across {k} positions", "chi2": float(friedman.statistic), "df": k - 1,
                  "p": float(friedman.pvalue), "kendall_w": float(friedman.statistic / (full.shape[0] * (k - 1)))}


def analyze(tables: StudyTables) -> tuple[StudyValues, dict[str, Any]]:
    """The values and every statistic of the study, as the report's JSON has them."""
    study = tables.study
    labels = study.condition_labels
    values = measures(tables)
    sessions = {int(s["participant"]): s for s in tables.sessions}
    rows = len(williams_square(len(labels)))
    notes = []
    if len(labels) == 1:
        notes.append("one condition: no paired test and no order effect")
    every = int(np.all(np.isfinite(values.returns.values), axis=1).sum())
    if every % rows:
        notes.append(f"{every} participants played every condition, not a multiple of the Latin square's {rows} rows:"
                     " the orders are not balanced")
    result: dict[str, Any] = {
        "study": study_record(study),
        "participants": {"analysed": len(values.participants), "every_condition": every, "sessions": len(tables.sessions),
                         "finished_sessions": sum(bool(s["finished"]) for s in tables.sessions),
                         "per_order_row": {str(r): sum(1 for p in values.participants if order_row(p, len(labels)) == r)
                                           for r in range(rows)}},
        "games": {"recorded": len(tables.games), "counted": sum(1 for g in tables.games if g["counted"] and not g["practice"])},
        "returns": condition_summaries(values.returns, labels),
        "likert": {m.name: condition_summaries(m, labels) for m in values.likert},
        "paired_tests": [row for m in [values.returns, *values.likert] for row in paired_tests(m, labels)],
        "order_effects": order_effects(values.by_position),
        "notes": notes,
        "per_participant": [{"participant": p, "token_hash": sessions.get(p, {}).get("token_hash", ""),
                             "order": sessions.get(p, {}).get("order", ""), "order_row": order_row(p, len(labels)),
                             "finished": bool(sessions.get(p, {}).get("finished", False)),
                             "return": _by_label(values.returns.values[i], labels),
                             **{m.name: _by_label(m.values[i], labels) for m in values.likert}}
                            for i, p in enumerate(values.participants)],
    }
    return values, result


def _by_label(row: np.ndarray, labels: Sequence[str]) -> dict[str, float | None]:
    return {label: None if np.isnan(v) else float(v) for label, v in zip(labels, row, strict=True)}


def _number(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)


def _mean_se(summary: dict[str, Any], decimals: int) -> str:
    """``mean ± se`` of a summary; blank parts where there is no value."""
    mean, se = summary["mean"], summary["se"]
    return "" if mean is None else f"{mean:.{decimals}f}" + ("" if se is None else f" ± {se:.{decimals}f}")


def report_markdown(study: StudyConfig, result: dict[str, Any]) -> str:
    """``analysis.md``: the tables of the JSON result, with how to read them."""
    people = result["participants"]
    parts = [f"# Study {study.name!r}: analysis", "",
             f"{people['analysed']} participants with a counted game ({people['every_condition']} with every condition) of"
             f" {people['sessions']} sessions ({people['finished_sessions']} finished); participants per Latin-square row:"
             f" {people['per_order_row']}. Mean ± standard error across participants of each participant's mean;"
             " practice rounds left out.", ""]
    returns = [{"condition": s["condition"], "n": s["n"], "team return": _mean_se(s, 1)}
               for s in result["returns"]]
    parts += ["## Team return per condition (sparse, 20 per soup)", "",
              markdown_table(returns, ["condition", "n", "team return"]), ""]
    if result["likert"]:
        likert = [{"question": q, "condition": s["condition"], "n": s["n"], "score": _mean_se(s, 2)}
                  for q, summaries in result["likert"].items() for s in summaries]
        parts += ["## Likert scores per condition", "", markdown_table(likert, ["question", "condition", "n", "score"]), ""]
    parts += ["## Paired tests across participants", ""]
    if result["paired_tests"]:
        tests = [{"measure": r["measure"], "pair": f"{r['a']} − {r['b']}", "n": r["n"],
                  "mean difference": _number(r["mean_difference"]),
                  "paired t": f"t({r['df']}) = {r['t']:.2f}, p = {r['p_t']:.3g} (BH {r['p_t_bh']:.3g})" if "t" in r else "",
                  "d_z": _number(r.get("d_z")),
                  "Wilcoxon": f"W = {r['w']:g}, p = {r['p_wilcoxon']:.3g} (BH {r['p_wilcoxon_bh']:.3g})" if "w" in r else "",
                  "r (rank-biserial)": _number(r.get("r_rank_biserial")), "skipped": r.get("skipped", "")}
                 for r in result["paired_tests"]]
        parts += [markdown_table(tests, ["measure", "pair", "n", "mean difference", "paired t", "d_z", "Wilcoxon",
                                         "r (rank-biserial)", "skipped"]),
                  "", f"Two-sided; BH: Benjamini-Hochberg adjusted over the pairs of one measure; α = {ALPHA}.", ""]
    else:
        parts += ["One condition: no paired test.", ""]
    order = result["order_effects"]
    positions = [{"position": p["position"], "n": p["n"], "team return": _mean_se(p, 1)}
                 for p in order["positions"]]
    parts += ["## Order effects: team return by position in the participant's order", "",
              markdown_table(positions, ["position", "n", "team return"]), "", f"Test: {_order_test(order)}.", ""]
    if result["notes"]:
        parts += ["## Notes", "", *(f"- {n}" for n in result["notes"]), ""]
    return "\n".join(parts)


def _order_test(order: dict[str, Any]) -> str:
    """The order-effect test in words: which, its result, over how many participants."""
    text = order["test"]
    if order.get("p") is not None:
        text += f", chi2({order['df']}) = {order['chi2']:.2f}, p = {order['p']:.3g}, Kendall's W = {order['kendall_w']:.2f}"
    if order.get("p_wilcoxon") is not None:
        text += f", W = {order['w']:g}, p = {order['p_wilcoxon']:.3g}, r = {order['r_rank_biserial']:.2f}"
    if "skipped" in order:
        text += f" ({order['skipped']})"
    return f"{text}; over {order['n']} participants"


def write_report(study: StudyConfig, values: StudyValues, result: dict[str, Any], out: Path) -> list[Path]:
    """``analysis.json``, ``analysis.md``, ``returns_by_condition.png`` and (with Likert items)
    ``likert.png`` in ``out``; their paths."""
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "analysis.json", out / "analysis.md"]
    files[0].write_text(json.dumps(result, indent=1, allow_nan=False))  # NaN is null here (_clean_nan)
    files[1].write_text(report_markdown(study, result))
    files.append(paired_values_png(values.returns.values, study.condition_labels, out / "returns_by_condition.png",
                                   f"study {study.name}: team return per condition, each participant's joined"))
    if values.likert_counts:
        points = {q.id: [q.scale.label(v) if q.scale else str(v) for v in (q.scale.points if q.scale else [])]
                  for q in study.likert_questions}
        files.append(likert_diverging_png(values.likert_counts, points, out / "likert.png",
                                          f"study {study.name}: post-round answers per condition"))
    return files


def _clean_nan(value: Any) -> Any:
    """NaN as null, everywhere in a JSON-bound structure."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: _clean_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean_nan(v) for v in value]
    return value


def _metric(*parts: str) -> str:
    return "/".join(_METRIC_UNSAFE.sub("_", p) for p in parts)


def summary_metrics(result: dict[str, Any]) -> dict[str, float]:
    """The parent run's metrics: ``study/return_mean/<condition>``, ``study/<question>_mean/<condition>``,
    their ``_se``, and each pair's ``study/p_t|p_wilcoxon|d_z|r_rank_biserial/<measure>/<a>_vs_<b>``."""
    metrics: dict[str, float] = {"study/participants": result["participants"]["analysed"]}
    for name, summaries in [(RETURN, result["returns"]), *result["likert"].items()]:
        for s in summaries:
            metrics[_metric("study", f"{name}_mean", s["condition"])] = s["mean"]
            metrics[_metric("study", f"{name}_se", s["condition"])] = s["se"]
    for r in result["paired_tests"]:
        for key in ("p_t", "p_wilcoxon", "d_z", "r_rank_biserial"):
            if r.get(key) is not None:
                metrics[_metric("study", key, r["measure"], f"{r['a']}_vs_{r['b']}")] = r[key]
    if result["order_effects"].get("p") is not None:
        metrics["study/order_p"] = result["order_effects"]["p"]
    return {k: v for k, v in metrics.items() if v is not None}


def log_analysis(cfg: StudyCommandConfig, result: dict[str, Any], files: Sequence[Path]) -> str:
    """One MLflow parent run for the study (its settings, the summary metrics, the report's files) and a
    child run per analysed participant (their order and values); the parent's id."""
    study = cfg.study
    params = {"study": study_record(study), "participants": result["participants"]["analysed"]}
    with tracking.run(cfg.tracking.experiment, f"study/{study.name}", params=params, root=cfg.tracking.root,
                      tags={"kind": "study_analysis", "study": study.name}) as parent_id:
        tracking.log_metrics(parent_id, summary_metrics(result), step=0)
        for person in result["per_participant"]:
            child_params = {k: person[k] for k in ("participant", "token_hash", "order", "order_row", "finished")}
            with tracking.run(cfg.tracking.experiment, f"study/{study.name}/participant{person['participant']}",
                              params=child_params, root=cfg.tracking.root, parent_run_id=parent_id,
                              tags={"kind": "study_participant", "study": study.name}) as child_id:
                metrics = {_metric("participant", measure, label): v for measure in [RETURN, *result["likert"]]
                           for label, v in person[measure].items() if v is not None}
                tracking.log_metrics(child_id, metrics, step=0)
        for path in files:
            tracking.log_artifact(parent_id, path)
    return parent_id


def analyze_command(cfg: StudyCommandConfig, log: Callable[[str], Any] = print) -> dict[str, Any]:
    """``bnash study analyze``: the statistics, the report in ``analysis_dir``, and MLflow; the JSON result.

    Raises:
        StudyAnalysisError: no data. FileExistsError: a report there already (without overwrite).
        TrackingError: the tracking root cannot be written.
    """
    tracking.check_root(cfg.tracking.root)
    out = cfg.under_study_dir(cfg.analysis_dir)
    refuse_overwrite([out / "analysis.json", out / "analysis.md"], cfg.overwrite)
    values, result = analyze(collect(cfg))
    result = _clean_nan(result)
    files = write_report(cfg.study, values, result, out)
    run_id = log_analysis(cfg, result, files)
    for s in result["returns"]:
        log(f"{s['condition']:>20}: team return {_mean_se(s, 1)} (n = {s['n']})")
    for r in result["paired_tests"]:
        if r["measure"] == RETURN:
            tested = (f"paired t p = {r['p_t']:.3g}, d_z = {r['d_z']:.2f}; Wilcoxon p = {r['p_wilcoxon']:.3g},"
                      f" r = {r['r_rank_biserial']:.2f}") if "p_wilcoxon" in r else r.get("skipped", "")
            diff = "" if r["mean_difference"] is None else f"{r['mean_difference']:+.1f}"
            log(f"{r['a']} − {r['b']}: {diff} ({tested})")
    for note in result["notes"]:
        log(f"note: {note}")
    log(f"bnash study analyze: report in {out}; MLflow run {run_id} (experiment {cfg.tracking.experiment})")
    return result
