"""The paper's claims as one-sided tests, and each Bayes-Nash agent's gain over its condition's best.

The statistics step of ``bnash experiment``: from its results (per-seed means by experiment,
condition and agent) to p-values and relative gains. No MLflow, Ray or Hydra here.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import numpy as np

#: The paper's claims (REFERENCE §3), printed beside the results.
PAPER_CLAIMS = {
    "exp2_h_proxy/without_human_data": "Bayes-Nash > 40% above PPO_SP and PPO_noop",
    "exp2_h_proxy/with_human_data": "Bayes-Nash about 5% above PPO_BC",
    "exp1_ppo_sp/without_human_data": "Bayes-Nash slightly above PPO_SP",
    "exp1_ppo_sp/with_human_data": "",
}


#: Each claim of the paper as one-sided tests: (condition key, baseline agent, factor): Bayes-Nash's
#: per-seed means against ``factor`` x the baseline's.
CLAIM_TESTS = {
    "exp2_h_proxy/without_human_data": [("PPO_SP", 1.4), ("PPO_noop0.75", 1.4), ("PPO_SP", 1.0), ("PPO_noop0.75", 1.0)],
    "exp2_h_proxy/with_human_data": [("PPO_BC", 1.0)],
    "exp1_ppo_sp/without_human_data": [("PPO_SP", 1.0)],
}


def claim_tests(results: dict[str, Any], bayes_nash: Collection[str]) -> dict[str, list[dict[str, Any]]]:
    """Welch's t-test (one-sided, scipy) of each claim: Bayes-Nash > factor x baseline, per-seed means.

    ``bayes_nash`` names the Bayes-Nash agents; each condition's first one is tested."""
    from scipy import stats

    out: dict[str, list[dict[str, Any]]] = {}
    for key, checks in CLAIM_TESTS.items():
        exp, cond = key.split("/")
        agents = results.get(exp, {}).get(cond, {})
        bayes = next((v for a, v in agents.items() if a in bayes_nash), None)
        for baseline, factor in checks:
            if bayes is None or baseline not in agents or len(bayes["per_seed"]) < 2:
                continue
            mine = np.array(list(bayes["per_seed"].values()))
            theirs = factor * np.array(list(agents[baseline]["per_seed"].values()))
            if np.ptp(mine) == 0 and np.ptp(theirs) == 0:  # no spread: the test is undefined
                p = 0.0 if mine.mean() > theirs.mean() else 1.0
            else:
                p = float(stats.ttest_ind(mine, theirs, equal_var=False, alternative="greater").pvalue)
            label = f"> {baseline}" if factor == 1.0 else f"> {factor:g} x {baseline}"
            out.setdefault(key, []).append({"claim": label, "p": p})
    return out


def relative_gains(results: dict[str, Any], bayes_nash: Collection[str]) -> dict[str, float]:
    """Each Bayes-Nash agent's gain over the best other agent of its condition, in percent, by
    ``"<experiment>/<condition>/<agent>"``; none where no other agent scored."""
    gains = {}
    for experiment, conditions in results.items():
        for condition, agents in conditions.items():
            others = [v["mean"] for a, v in agents.items() if a not in bayes_nash]
            if not others or max(others) <= 0:
                continue
            for agent, v in agents.items():
                if agent in bayes_nash:
                    gains[f"{experiment}/{condition}/{agent}"] = 100 * (v["mean"] / max(others) - 1)
    return gains


def paired_seed_difference(mine: Mapping[int, float], base: Mapping[int, float]) -> dict[str, Any]:
    """``mine`` minus ``base`` seed by seed, over the seeds both have (in ``mine``'s order): the mean
    difference, its standard error, and the one-sided paired t-test's p that ``mine`` is higher (with
    no spread the sign decides)."""
    from scipy import stats

    seeds = [s for s in mine if s in base]
    diff = np.array([mine[s] - base[s] for s in seeds])
    stderr = float(stats.sem(diff)) if len(diff) > 1 else float("nan")
    if len(diff) > 1 and diff.std() > 0:
        p = float(stats.ttest_1samp(diff, 0.0, alternative="greater").pvalue)
    else:
        p = float(diff.mean() <= 0)
    return {"seeds": seeds, "diff": float(diff.mean()), "stderr": stderr, "p_greater": p}

