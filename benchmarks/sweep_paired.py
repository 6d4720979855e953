"""Paired differences between the cells of a finished sweep, seed by seed, from its MLflow runs.

A sweep's table (``benchmarks/results/sweeps/<name>/results.json``) gives each cell's mean ± SE
across the episode seeds. Cells that share their seeds and models are better compared seed by
seed: this script reads each job's per-seed means (``eval/seed<s>/sparse_return``) from the
tracking store the sweep logged to, and writes, for each asked pair of cells, the mean of the
per-seed differences ± its SE and a one-sided paired t-test (scipy), as ``benchmarks/ablations.py``
does. Ends with one JSON line.

    python benchmarks/sweep_paired.py --sweep types --axis types --partner h_proxy \\
        --pairs population:paper population_human_data:human_data
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from bnash import tracking
from bnash.evaluate.claims import paired_seed_difference
from bnash.tables import markdown_table

RESULTS = Path(__file__).resolve().parent / "results" / "sweeps"


def per_seed_means(run_id: str) -> dict[int, float]:
    """Each episode seed's mean sparse return in one job's MLflow run."""
    metrics = tracking.get_run(run_id).data.metrics
    prefix, suffix = "eval/seed", "/sparse_return"
    return {int(k[len(prefix):-len(suffix)]): float(v) for k, v in metrics.items()
            if k.startswith(prefix) and k.endswith(suffix)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", required=True, help="the sweep's folder under benchmarks/results/sweeps/")
    parser.add_argument("--axis", required=True, help="the swept column that names the cells compared")
    parser.add_argument("--partner", required=True, help="the partner.policy the compared cells share")
    parser.add_argument("--pairs", nargs="+", required=True, help="CELL:REFERENCE pairs of --axis values")
    parser.add_argument("--tracking-root", default="mlruns", help="the store the sweep logged to")
    args = parser.parse_args()
    folder = RESULTS / args.sweep
    rows = json.loads((folder / "results.json").read_text())["rows"]
    cells = {row[args.axis]: row for row in rows if row["partner.policy"] == args.partner}
    wanted = [pair.split(":") for pair in args.pairs]
    for name in {n for pair in wanted for n in pair}:
        if name not in cells:
            raise SystemExit(f"sweep_paired.py: no cell {args.axis}={name} with partner {args.partner}; the cells are"
                             f" {sorted(cells)}")
    tracking.configure(args.tracking_root)
    out = []
    for mine, base in wanted:
        result = paired_seed_difference(per_seed_means(cells[mine]["run_id"]), per_seed_means(cells[base]["run_id"]))
        out.append({"cell": mine, "reference": base, "partner": args.partner, **result})
        print(f"{mine} minus {base} with {args.partner}: {result['diff']:+.1f} ± {result['stderr']:.1f}"
              f" (one-sided p = {result['p_greater']:.3g}, seeds {result['seeds']})")
    columns = ["cell", "minus", "partner", "paired difference", "p (one-sided, >)"]
    table = markdown_table([dict(zip(columns, [r["cell"], r["reference"], r["partner"], f"{r['diff']:+.1f} ± {r['stderr']:.1f}",
                                               f"{r['p_greater']:.3g}"], strict=True)) for r in out], columns)
    (folder / "paired.json").write_text(json.dumps(out, indent=1) + "\n")
    (folder / "paired.md").write_text(f"# Sweep `{args.sweep}`: paired differences by episode seed\n\n"
                                      f"Written by benchmarks/sweep_paired.py from the jobs' MLflow runs.\n\n{table}\n")
    print(json.dumps({f"{r['cell']}_minus_{r['reference']}": round(r["diff"], 2) for r in out}))


if __name__ == "__main__":
    main()
