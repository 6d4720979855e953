"""Carroll et al. 2019's numbers on every layout: what bnash's tables stand beside.

From the result pickles of HumanCompatibleAI/human_aware_rl (``human_aware_rl/data/``), as
``REFERENCE.md`` §7 gives them. PPO and PBT rows: mean ± standard error (ddof = 1) across the 5
training seeds' means. BC rows and human-human: the pickles' own mean ± standard error. Where a
pairing has two entries they are its two player orders (0 / 1); H_proxy is the test-split clone
("BC_test"), ``PPO_H_proxy`` the PPO agent trained with H_proxy itself (a ceiling), and the
human-human figure is over the first 400 steps of each game. Sparse team reward per 400-step
episode. Pure data: no Ray, MLflow or Hydra.
"""

from __future__ import annotations

import numpy as np

Estimate = tuple[float, float]  # (mean, standard error)

PAIRINGS = ("PPO_SP + PPO_SP", "PPO_SP + H_proxy", "PBT + H_proxy", "BC + H_proxy", "PPO_BC + H_proxy",
            "PPO_H_proxy + H_proxy", "BC + BC", "H_proxy + H_proxy", "human + human")

_COLUMNS = {  # layout -> one tuple of estimates per pairing, in PAIRINGS order
    "cramped_room": (((198.8, 4.5),), ((96.8, 5.9), (111.2, 3.4)), ((84.2, 7.6), (113.6, 7.9)),
                     ((103.5, 3.4), (110.0, 3.4)), ((156.4, 1.7), (163.9, 1.8)), ((163.7, 1.5), (169.9, 1.2)),
                     ((109.5, 2.4),), ((115.0, 3.3),), ((97.5, 4.3),)),
    "asymmetric_advantages": (((167.2, 4.1),), ((37.5, 5.2), (103.2, 3.3)), ((56.6, 16.7), (93.0, 3.8)),
                              ((136.5, 7.0), (137.5, 8.4)), ((72.6, 21.7), (178.8, 3.0)),
                              ((127.0, 13.9), (185.2, 7.7)), ((136.0, 5.3),), ((140.5, 7.5),), ((158.3, 8.0),)),
    "coordination_ring": (((190.8, 4.7),), ((66.9, 12.4), (72.8, 11.5)), ((70.8, 6.4), (79.9, 5.0)),
                          ((59.0, 5.4), (70.0, 4.0)), ((126.4, 3.6), (129.8, 4.0)), ((146.5, 3.6), (142.0, 1.8)),
                          ((67.0, 5.1),), ((67.0, 4.7),), ((84.6, 3.9),)),
    "forced_coordination": (((151.9, 3.7),), ((23.2, 3.0), (37.9, 8.3)), ((13.8, 2.0), (28.4, 7.1)),
                            ((20.5, 4.3), (31.0, 5.0)), ((58.9, 3.3), (76.9, 2.6)), ((90.9, 4.4), (79.8, 2.4)),
                            ((25.5, 4.4),), ((30.0, 4.3),), ((94.0, 8.0),)),
    "counter_circuit": (((122.3, 4.2),), ((31.0, 1.8), (32.0, 3.7)), ((39.8, 5.1), (32.6, 4.3)),
                        ((38.0, 4.0), (44.0, 3.0)), ((69.5, 2.4), (57.6, 2.8)), ((83.6, 5.4), (82.0, 7.0)),
                        ((48.0, 3.2),), ((47.5, 2.1),), ((66.7, 3.1),)),
}

#: layout -> pairing -> its estimates (one, or one per player order).
CARROLL_2019: dict[str, dict[str, tuple[Estimate, ...]]] = {
    layout: dict(zip(PAIRINGS, columns, strict=True)) for layout, columns in _COLUMNS.items()}


def carroll_mean(layout: str, pairing: str) -> float:
    """Carroll et al.'s figure for ``pairing`` on ``layout``: the mean of its player orders."""
    return float(np.mean([mean for mean, _ in CARROLL_2019[layout][pairing]]))


def carroll_text(layout: str, pairing: str) -> str:
    """``"96.8 ± 5.9 / 111.2 ± 3.4"``: the pairing's estimates as published; "" where there are none."""
    found = CARROLL_2019.get(layout, {}).get(pairing)
    return " / ".join(f"{mean:.1f} ± {stderr:.1f}" for mean, stderr in found) if found else ""
