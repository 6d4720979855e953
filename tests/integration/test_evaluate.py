"""bnash evaluate: pairings over seeds and positions, user partners, MLflow, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bnash import tracking
from bnash.cli import main
from bnash.evaluate.harness import AgentSpec, evaluate_pairing, run_unit

FAST = ["env.horizon_steps=30", "seeds=[0,1]", "episodes_per_seed=2", "parallel=false", "gif=false"]


def _run_evaluate(tmp_path: Path, *overrides: str, capsys) -> dict:
    main(["evaluate", *FAST, f"tracking.root={tmp_path / 'mlruns'}", f"output_dir={tmp_path / 'out'}",
          f"hydra.run.dir={tmp_path / 'h'}", *overrides])
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_user_partner_by_import_path_is_evaluated(tmp_path: Path, capsys) -> None:
    from user_partner import AlwaysInteract

    AlwaysInteract.calls = 0
    summary = _run_evaluate(tmp_path, "agent.kind=policy", "agent.policy=random", "agent.name=random",
                            "partner._target_=user_partner.AlwaysInteract", "+partner.params.bias=2.0",
                            capsys=capsys)
    assert summary["partner"] == "AlwaysInteract" and summary["agent"] == "random"
    assert AlwaysInteract.calls >= 30 * 2  # it played every step of every unit
    tracking.configure(tmp_path / "mlruns")
    runs = tracking.search_runs("bnash-eval", root=tmp_path / "mlruns")
    assert len(runs) == 1 and runs[0].info.status == "FINISHED"
    assert "eval/sparse_return" in runs[0].data.metrics and "eval/seed1/sparse_return" in runs[0].data.metrics


def test_bad_evaluation_config_fails_before_any_episode(tmp_path: Path) -> None:
    cases = [
        (["agent.kind=policy", "agent.policy=no_such_agent"], "unknown policy 'no_such_agent'"),
        (["agent.kind=bayes_nash", "agent.bayes_nash.k=0"], "k must be >= 1, got 0"),
        (["agent.kind=bayes_nash", "agent.bayes_nash.horizon=0"], "horizon (H) must be >= 1, got 0"),
        (["episodes_per_seed=0"], "episodes_per_seed must be an even number >= 2"),
        (["env.layout=atlantis"], "unknown layout 'atlantis'"),
        (["partner.policy=/nowhere/model.pt"], "policy file '/nowhere/model.pt' does not exist"),
    ]
    for overrides, message in cases:
        with pytest.raises(SystemExit) as err:
            main(["evaluate", *FAST, "agent.kind=policy", "agent.policy=random", *overrides,
                  f"hydra.run.dir={tmp_path}", f"tracking.root={tmp_path / 'mlruns'}"])
        assert message in str(err.value), (overrides, str(err.value))
    assert not (tmp_path / "mlruns" / "mlflow.db").exists()  # nothing ran, nothing was logged


def test_results_do_not_depend_on_how_units_are_run() -> None:
    agent, partner = AgentSpec("random", policy="random"), AgentSpec("noop", policy="noop(random,0.5)")
    serial = evaluate_pairing(agent, partner, "cramped_room", [0, 1, 2], 2, 25)

    def reversed_runner(a, p, layout, todo, n, horizon):  # another worker order
        out = [run_unit(a, p, layout, s, pos, n, horizon) for s, pos in reversed(todo)]
        return list(reversed(out))

    shuffled = evaluate_pairing(agent, partner, "cramped_room", [0, 1, 2], 2, 25, reversed_runner)
    assert [u.sparse_returns for u in serial.units] == [u.sparse_returns for u in shuffled.units]
    assert serial.summary() == shuffled.summary()
    assert {u.position for u in serial.units} == {"agent_first", "agent_second"}
    means = serial.per_seed_means()
    assert serial.summary()[0] == pytest.approx(np.mean(list(means.values())))
