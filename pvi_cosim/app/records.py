"""run.json of the commands other than `run` (whose record the runner keeps): `simulate`, `sweep`.
The record's layout and the files it lists are `pvi_cosim.io.run_record`'s."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pvi_cosim.io.run_record import RunRecord, fmu_entries, sha256

if TYPE_CHECKING:
    from pvi_cosim.app.sweepfile import Sweep


def simulate_record(out: Path, fmu: Path, settings: dict[str, Any]) -> RunRecord:
    """`OUT.run.json` beside simulate's result file `OUT.csv`: simulate writes single files, often several
    into one folder (the current one), so its record is named after the file it describes. Written by
    `finish` only, after the result: an input refused on the way leaves nothing."""
    record = RunRecord("simulate", out.parent, path=out.with_name(f"{out.stem}.run.json"),
                       fmus=fmu_entries([fmu]), settings=settings)
    input_file = settings.get("input_file")
    if input_file:
        record.set(input_file={"path": str(Path(input_file).resolve()), "sha256": sha256(Path(input_file))})
    return record


def sweep_record(sweep: Sweep, out_dir: Path) -> RunRecord:
    """run.json of a sweep folder, written by `finish_sweep_record` when the sweep ends (a refused
    scheduler or sweep leaves none; the points themselves are stored as they finish)."""
    base = sweep.base
    comps = base.system(sweep.case).components
    record = RunRecord(
        "sweep", out_dir,
        sweep={"file": str(sweep.path.resolve()), "sha256": sha256(sweep.path), "name": sweep.name,
               "resolved": sweep.model.model_dump(mode="json")},
        scenario={"file": str(base.path.resolve()), "sha256": sha256(base.path), "name": base.name,
                  "case": sweep.case, "overrides": list(base.overrides),
                  "resolved": base.model.model_dump(mode="json")},
        fmus=fmu_entries(Path(c.fmu) for c in comps),
        case_fmus={sweep.case: {c.name: str(Path(c.fmu).resolve()) for c in comps}})
    return record


def finish_sweep_record(record: RunRecord, rows: list[dict[str, Any]], files: list[Path], *, interrupted: bool,
                        final: tuple[str, ...]) -> None:
    """Every point's status (the sweep's "cases", by point index) and the folder's files; the status is
    ok when every point reached a final status, else interrupted or failed."""
    for row in rows:
        record.case(str(row.get("index")), key=row.get("key"), status=row.get("status"),
                    reason=row.get("reason") or None)
    record.set(counts=dict(Counter(str(r.get("status")) for r in rows)))
    record.add_files(files)
    ok = all(r.get("status") in final for r in rows)
    record.finish("interrupted" if interrupted else "ok" if ok else "failed")
