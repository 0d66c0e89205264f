"""contactguard-bench: world-model throughput, rollout and guard latency, simulator throughput.

    contactguard-bench                       # JSON to outputs/bench/world_model.json + a table
    contactguard-bench --only='[rollout,guard]' --repeats=50 --threads=1
    contactguard-bench --config_path=bench.json   # every field of BenchConfig, e.g. a tiny model for a smoke run

The measurements (and what each row means) are in ``lerobot_contactguard.bench``; this command runs them,
prints one table per benchmark and writes the JSON.
"""

import json
import logging

import draccus

from lerobot_contactguard.bench import BenchConfig, run_benchmarks
from lerobot_contactguard.scripts.cli import cli_main

logger = logging.getLogger("contactguard-bench")


def format_table(rows: list[dict]) -> str:
    """One aligned text table per benchmark kind."""
    blocks = []
    for kind in dict.fromkeys(row["benchmark"] for row in rows):
        group = [row for row in rows if row["benchmark"] == kind]
        columns = list(dict.fromkeys(key for row in group for key in row))
        cells = [[str(row.get(col, "")) for col in columns] for row in group]
        widths = [max(len(col), *(len(r[i]) for r in cells)) for i, col in enumerate(columns)]
        lines = ["  ".join(col.ljust(w) for col, w in zip(columns, widths, strict=True))]
        lines.append("  ".join("-" * w for w in widths))
        lines += ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)) for r in cells]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def run(cfg: BenchConfig) -> dict:
    """Runs the benchmarks and writes their result to ``cfg.output`` (folders created)."""
    result = run_benchmarks(cfg)
    cfg.output.parent.mkdir(parents=True, exist_ok=True)
    cfg.output.write_text(json.dumps(result, indent=2))
    return result


@cli_main("contactguard-bench")
def main(argv: list[str] | None = None) -> None:
    """Console entry point: parse the flags, run the benchmarks, print the table, write the JSON."""
    cfg = draccus.parse(config_class=BenchConfig, args=argv)
    result = run(cfg)
    print(format_table(result["rows"]))
    logger.info("wrote %s", cfg.output)


if __name__ == "__main__":
    main()
