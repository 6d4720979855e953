"""A study config: the example composes into typed objects, and each bad value stops it in one line
naming the value and what is allowed."""

from __future__ import annotations

from typing import Any

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from bnash.cli import CONF_DIR
from bnash.config import PlayerConfig, PlayerKind
from bnash.study.schema import (
    EndConfig,
    LikertScale,
    PracticeConfig,
    QuestionConfig,
    QuestionKind,
    StudyCommandConfig,
    StudyConfig,
    TextsConfig,
)

LIKERT = QuestionConfig(id="fluency", text="Fluent?", scale=LikertScale(1, 7, ["no", "yes"]))


def _study(**changes: Any) -> StudyConfig:
    settings: dict[str, Any] = {
        "name": "t", "conditions": [PlayerConfig(name="a", policy="stay"), PlayerConfig(name="b", policy="random")],
        "questions": [LIKERT, QuestionConfig(id="note", kind=QuestionKind.text, text="Notes?")],
        "end": EndConfig(completion_code="CODE"), "practice": PracticeConfig(rounds=0),
    }
    return StudyConfig(**(settings | changes))


def test_the_example_study_composes_into_typed_objects() -> None:
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = OmegaConf.to_object(compose(config_name="study", overrides=["study=example"]))
    assert isinstance(cfg, StudyCommandConfig) and isinstance(cfg.study, StudyConfig)
    study = cfg.study
    assert study.condition_labels == ["bayes_nash", "ppo_sp"]
    assert all(isinstance(c, PlayerConfig) for c in study.conditions) and study.conditions[0].kind == PlayerKind.bayes_nash
    assert [q.kind for q in study.questions] == [QuestionKind.likert] * 3 + [QuestionKind.text]
    assert all(isinstance(q.scale, LikertScale) for q in study.likert_questions)
    assert study.num_games == 5 and study.max_games_per_token == 7 and cfg.study_dir.endswith("studies/example")
    assert set(study.read_texts()) == {"consent", "instructions", "end"}


@pytest.mark.parametrize(("changes", "message"), [
    ({"conditions": []}, "study 't': conditions is empty"),
    ({"questions": [QuestionConfig(id="q", text="Q?")]}, "Likert question 'q' has no scale"),
    ({"layouts": ["atlantis"]}, "unknown layout 'atlantis'; known layouts: asymmetric_advantages"),
    ({"layouts": []}, "layouts is empty"),
    ({"conditions": [PlayerConfig(name="a", policy="ppo_spp")]}, "condition 'a': agent 'a': unknown policy 'ppo_spp'"),
    ({"conditions": [PlayerConfig(name="a", kind="robot")]}, "player kind must be 'policy' or 'bayes_nash'"),
    ({"practice": PracticeConfig(partner=PlayerConfig(policy="nobody"))}, "practice partner: agent 'nobody'"),
    ({"texts": TextsConfig(consent="texts/missing.md")}, "the consent text file"),
    ({"conditions": [PlayerConfig(policy="stay"), PlayerConfig(policy="stay")]}, "distinct labels"),
    ({"questions": [QuestionConfig(id="q", text="Q?", scale=LikertScale(1, 1))]}, "must have 2 to 11 points"),
    ({"questions": [QuestionConfig(id="q", text="Q?", scale=LikertScale(1, 5, ["a", "b", "c"]))]}, "3 labels"),
    ({"questions": [QuestionConfig(id="q", kind=QuestionKind.text, text="Q?", scale=LikertScale())]}, "has a scale"),
    ({"questions": [LIKERT, LIKERT]}, "question ids must be distinct"),
    ({"end": EndConfig(completion_code=" ")}, "end.completion_code is empty"),
    ({"name": "a b"}, "study name must be letters"),
    ({"tick_ms": 1}, "tick_ms must be at least 10"),
    ({"rounds_per_condition": 0}, "rounds_per_condition must be >= 1"),
    ({"limits": {"games_per_token": 2}}, "games_per_token 2 is fewer than the 4 games"),
    ({"questions": [QuestionConfig(id="q", kind=QuestionKind.text, text="Q?", max_chars=10_000)]},
     "cannot carry a free-text answer of 10000 characters"),
])
def test_each_bad_value_stops_the_study_in_one_line(changes: dict[str, Any], message: str) -> None:
    if isinstance(changes.get("limits"), dict):
        from bnash.study.schema import LimitsConfig

        changes = changes | {"limits": LimitsConfig(**changes["limits"])}
    with pytest.raises(ValueError, match=message) as err:
        _study(**changes)
    assert "\n" not in str(err.value)



def test_a_bad_study_stops_the_command_before_it_starts(tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    from bnash.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["study", "tokens", "study.layouts=[atlantis]", f"study_dir={tmp_path}"])
    assert str(stop.value).startswith("bnash study tokens: study 'example': unknown layout 'atlantis'")
    assert "\n" not in str(stop.value) and not list(tmp_path.iterdir())
