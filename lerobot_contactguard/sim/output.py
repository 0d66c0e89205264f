"""What contactguard-sim wrote in an output folder: ``contactguard_sim.json`` lists it, so that
``overwrite=true`` deletes only that and ``resume=true`` may regenerate a split a hard kill left behind."""

from __future__ import annotations

import json
from pathlib import Path

from lerobot_contactguard.sim.constants import MANIFEST_FILE, SPLITS

RUN_MANIFEST = "contactguard_sim.json"
"""Top-level record of the entries of ``output_dir`` that contactguard-sim wrote."""
REPORT_DIR = "report"
REPORT_FILES = ("report.json", "report.md")


def owned_entries(output_dir: Path) -> set[str]:
    """Names of the entries of ``output_dir`` that contactguard-sim wrote: those its run manifest lists, and
    (outputs of older versions) split folders with a split manifest and a report folder of report files."""
    output_dir = Path(output_dir)
    manifest = output_dir / RUN_MANIFEST
    owned = set(json.loads(manifest.read_text())["entries"]) | {RUN_MANIFEST} if manifest.is_file() else set()
    owned |= {s for s in SPLITS if (output_dir / s / MANIFEST_FILE).is_file()}
    report = output_dir / REPORT_DIR
    if report.is_dir() and (report / REPORT_FILES[0]).is_file():
        names = {p.name for p in report.iterdir()}
        if all(n in REPORT_FILES or (n.startswith("closure_") and n.endswith(".png")) for n in names):
            owned.add(REPORT_DIR)
    return {name for name in owned if (output_dir / name).exists()}


def record_entry(output_dir: Path, name: str) -> None:
    """Add ``name`` to the run manifest (atomically) before contactguard-sim creates it."""
    path = Path(output_dir) / RUN_MANIFEST
    entries = set(json.loads(path.read_text())["entries"]) if path.is_file() else set()
    if name in entries and path.is_file():
        return
    tmp = path.with_suffix(".tmp")
    record = {"written_by": "contactguard-sim", "entries": sorted(entries | {name})}
    tmp.write_text(json.dumps(record, indent=1) + "\n")
    tmp.replace(path)
