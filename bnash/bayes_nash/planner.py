"""One decision of the Bayes-Nash agent: k x k normal-form game over sampled action sequences.

From the current state s and the most likely type θ* = (π_R, π_H):

1. Roll π_R (robot seat) and π_H (human seat) out jointly for H steps from s, k times in one
   batch of k games: k robot sequences r_i and k human sequences h_j.
2. Play every pair (r_i, h_j) open-loop from s: k x k games stepped together by the simulator.
3. Payoffs, summed over the H steps: robot A[i, j] = team sparse + robot's own shaped reward;
   human B[i, j] = team sparse + human's own shaped reward.
4. Find the pure Nash equilibria of (A, B), keep the Pareto-optimal ones, pick one uniformly.
   With no pure equilibrium, play a uniformly random sequence (counted as a fallback).
   In ``mixed`` mode, mixed equilibria by support enumeration, the Pareto-optimal by expected
   payoff, and the robot's sequence drawn from its mixed strategy.

The robot plays the first action of its chosen sequence (or the first ``replan_every``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bnash.bayes_nash.game import mixed_nash_equilibria, select_equilibrium
from bnash.env.dynamics import rollout, step
from bnash.env.state import BatchState
from bnash.policies.base import Policy, sample_actions

EQUILIBRIUM_MODES = ("pure", "mixed")


@dataclass(frozen=True)
class Decision:
    """The outcome of one planning step.

    Attributes:
        robot_sequence: ``(H,)`` the chosen robot action sequence.
        num_equilibria, num_pareto: equilibria found, and how many of them are Pareto-optimal.
        fallback: no equilibrium was found; a random sequence was played.
        robot_payoff, human_payoff: ``(k, k)`` the game.
    """

    robot_sequence: np.ndarray
    num_equilibria: int
    num_pareto: int
    fallback: bool
    robot_payoff: np.ndarray
    human_payoff: np.ndarray


def sample_joint_sequences(
    state: BatchState, robot_seat: int, robot: Policy, human: Policy, k: int, horizon: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """k joint rollouts of H steps from game 0 of ``state``: robot and human sequences ``(k, H)``."""
    human_seat = 1 - robot_seat
    games = state.select(0).branch(k)
    robot_seq = np.empty((k, horizon), dtype=np.int64)
    human_seq = np.empty((k, horizon), dtype=np.int64)
    joint = np.empty((k, 2), dtype=np.int64)
    for t in range(horizon):
        robot_seq[:, t] = sample_actions(robot.action_probs(games, robot_seat), rng)
        human_seq[:, t] = sample_actions(human.action_probs(games, human_seat), rng)
        joint[:, robot_seat], joint[:, human_seat] = robot_seq[:, t], human_seq[:, t]
        games = step(games, joint).state
    return robot_seq, human_seq


def payoff_matrices(
    state: BatchState, robot_seat: int, robot_seq: np.ndarray, human_seq: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(k_r, k_h)`` payoffs of every (robot sequence i, human sequence j) pair, in one batched call.

    A[i, j] = team sparse + robot's shaped return; B[i, j] = team sparse + human's shaped return.
    """
    k_r, horizon = robot_seq.shape
    k_h = human_seq.shape[0]
    actions = np.empty((k_r * k_h, horizon, 2), dtype=np.int64)
    actions[:, :, robot_seat] = np.repeat(robot_seq, k_h, axis=0)
    actions[:, :, 1 - robot_seat] = np.tile(human_seq, (k_r, 1))
    out = rollout(state.select(0).branch(k_r * k_h), actions)
    team = out.sparse_return.sum(axis=1)
    robot_payoff = (team + out.shaped_return[:, robot_seat]).reshape(k_r, k_h).astype(np.float64)
    human_payoff = (team + out.shaped_return[:, 1 - robot_seat]).reshape(k_r, k_h).astype(np.float64)
    return robot_payoff, human_payoff


def decide(
    state: BatchState,
    robot_seat: int,
    robot: Policy,
    human: Policy,
    k: int,
    horizon: int,
    rng: np.random.Generator,
    equilibrium: str = "pure",
) -> Decision:
    """Plan from game 0 of ``state`` with the type (robot, human); see the module docstring."""
    robot_seq, human_seq = sample_joint_sequences(state, robot_seat, robot, human, k, horizon, rng)
    A, B = payoff_matrices(state, robot_seat, robot_seq, human_seq)
    if equilibrium == "pure":
        choice = select_equilibrium(A, B, rng)
        if choice.fallback or choice.robot_index is None:
            return Decision(robot_seq[rng.integers(k)], 0, 0, True, A, B)
        return Decision(robot_seq[choice.robot_index], choice.num_equilibria, choice.num_pareto, False, A, B)
    mixed = mixed_nash_equilibria(A, B)
    if not mixed:
        return Decision(robot_seq[rng.integers(k)], 0, 0, True, A, B)
    values = np.array([[x @ A @ y, x @ B @ y] for x, y in ((m.robot, m.human) for m in mixed)])
    keep = [
        e for e in range(len(mixed))
        if not np.any(np.all(values >= values[e], axis=1) & np.any(values > values[e], axis=1))
    ]
    chosen = mixed[keep[rng.integers(len(keep))]]
    i = int(rng.choice(k, p=chosen.robot / chosen.robot.sum()))
    return Decision(robot_seq[i], len(mixed), len(keep), False, A, B)
