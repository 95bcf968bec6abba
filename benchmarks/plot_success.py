"""Success rate against population, merged from several ``time_to_solve`` result files.

    python -m benchmarks.plot_success benchmarks/results/time_to_solve_cheetah_*native*.json \\
        --out docs/img/cheetah_cpu_success_vs_population.png \\
        --title "half-cheetah, fast options, K = 150, native backend: target (0.60 m) solved"

``benchmarks.time_to_solve`` writes one file per batch of runs (often one per
population, run on different days or machines). This merges their rows, checks
that no run appears twice and that all are of one task, prints the success
table (``time_to_solve.success_table``) and draws it as ``--plot`` of
``time_to_solve`` would.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from benchmarks.time_to_solve import plot_success, print_success_table, success_table


def merge_rows(paths: list[Path]) -> list[dict]:
    """The rows of every file, in order; ValueError on a repeated run or mixed tasks."""
    rows, seen = [], {}
    for path in paths:
        for row in json.loads(path.read_text()).get("rows", []):
            key = (row["run"], row["population"], row["generations"], row["seed"])
            if key in seen:
                raise ValueError(
                    f"{row['run']} population {row['population']}x{row['generations']} seed {row['seed']} "
                    f"is in both {seen[key]} and {path}"
                )
            seen[key] = path
            rows.append(row)
    tasks = sorted({r["task"] for r in rows})
    if len(tasks) > 1:
        raise ValueError(f"rows of more than one task: {', '.join(tasks)}")
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("files", nargs="+", type=Path, help="time_to_solve JSON files")
    parser.add_argument("--out", type=Path, required=True, help="the plot, PNG")
    parser.add_argument("--title", default=None, help="plot title (default: the task's name)")
    args = parser.parse_args(argv)
    try:
        rows = merge_rows(args.files)
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyError as e:
        print(f"error: a row lacks the field {e}; is every file time_to_solve's output?", file=sys.stderr)
        return 2
    if not rows:
        print("error: no rows in the given files", file=sys.stderr)
        return 2
    table = success_table(rows)
    print_success_table(table)
    plot_success(args.out, table, args.title or rows[0]["task"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
