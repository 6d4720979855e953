"""The population stages' training time per seed (cramped_room), from the pipeline's own records.

``bnash pipeline population.enabled=true`` writes each stage's wall-clock seconds to
``run_root/<layout>/seed<s>/stage_times.json`` (every run of a stage, resumed or extended, listed
under ``runs``); the shipped copies are
``benchmarks/results/training/pipeline_population_cramped_room_s<s>_stage_times.json``. This script
adds them up per seed: the extra training a training seed needs for the population types
(snapshots, biased partners, FCP, best responses). The cores were shared with other work while
these ran, so the times are upper bounds of the cost on 2 free cores.

Writes ``benchmarks/results/training/population_training_time.{md,json}``; ends with one JSON line:
minutes per seed and their maximum.
"""

from __future__ import annotations

import json
from pathlib import Path

from bnash.tables import markdown_table

TRAINING = Path(__file__).resolve().parent / "results" / "training"
STAGES = ("snapshots", "fcp", "biased", "br")


def seed_minutes(path: Path) -> dict[str, float]:
    """Minutes of each stage of one seed's stage_times.json, and their total."""
    times = json.loads(path.read_text())
    minutes = {stage: times[stage]["seconds"] / 60 for stage in STAGES if stage in times}
    return minutes | {"total": sum(minutes.values())}


def main() -> None:
    files = sorted(TRAINING.glob("pipeline_population_cramped_room_s*_stage_times.json"))
    per_seed = {int(f.stem.removesuffix("_stage_times").rsplit("_s", 1)[1]): seed_minutes(f) for f in files}
    rows = [{"seed": s, **{k: f"{v:.1f}" for k, v in m.items()}} for s, m in sorted(per_seed.items())]
    table = markdown_table(rows, ["seed", *STAGES, "total"])
    print(table)
    (TRAINING / "population_training_time.md").write_text(
        "`benchmarks/population_training_time.py`: wall-clock minutes of the population stages per training seed"
        " (cramped_room, from the pipeline's stage_times.json; the cores were shared with other work).\n\n" + table + "\n")
    line = {"minutes_per_seed": {s: round(m["total"], 1) for s, m in sorted(per_seed.items())},
            "max_minutes": round(max(m["total"] for m in per_seed.values()), 1)}
    (TRAINING / "population_training_time.json").write_text(json.dumps({"per_seed": per_seed, "summary": line}, indent=1))
    print(json.dumps(line))


if __name__ == "__main__":
    main()
