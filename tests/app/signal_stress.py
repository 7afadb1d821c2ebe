"""Not a test (too slow for the suite): SIGINT/SIGTERM at random moments of `pvi-cosim run
scenarios/hammer.yaml`, `python tests/app/signal_stress.py N` (docs/reliability.md).

Every interrupted run must end 130 with one stderr line, whole files for every case in metrics.json
and no temporary file; a run that exits 0 must have finished all its work (the signal came after)."""

from __future__ import annotations

import json
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def one(out: Path, rng: random.Random) -> tuple[bool, str]:
    p = subprocess.Popen([sys.executable, "-m", "pvi_cosim", "run", "scenarios/hammer.yaml", "--out", str(out),
                          "--quiet"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    delay = rng.uniform(0.5, 6.0)
    time.sleep(delay)
    sig = rng.choice([signal.SIGINT, signal.SIGTERM])
    p.send_signal(sig)
    if rng.random() < 0.3:
        time.sleep(rng.uniform(0.0, 0.5))
        p.send_signal(sig)
    _, err = p.communicate(timeout=300)
    lines = err.strip().splitlines()
    ok = p.returncode in (0, 130) and len(lines) <= 1 and "Traceback" not in err
    doc = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() else {"cases": {}}
    for case, m in doc["cases"].items():
        ok = ok and sum(1 for _ in open(out / f"{case}.csv")) - 1 == m["rows"]
    if out.exists():
        ok = ok and not [x for x in out.iterdir() if x.name.startswith(".")]
    if p.returncode == 0:
        ok = ok and len(doc["cases"]) == 5 and not any(m["partial"] for m in doc["cases"].values())
    return ok, f"delay {delay:.2f} s {signal.Signals(sig).name}: exit {p.returncode} {lines}"


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    rng = random.Random(16)
    bad = late = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n):
            out = Path(tmp) / str(i)
            ok, what = one(out, rng)
            late += "exit 0" in what
            if not ok:
                bad += 1
                print("BAD", what)
            shutil.rmtree(out, ignore_errors=True)
    print(f"{n} runs: {bad} wrong, {n - late} interrupted, {late} signalled after the work was done (exit 0)")


if __name__ == "__main__":
    main()
