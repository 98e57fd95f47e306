"""record.json of one GPU command (gpu_train.sh, gpu_sim2sim.sh): the card, exit code, wall time
since T0 and the command, the commit whose code ran (CHECKOUT, which gpu_checkout.sh writes into
the copy it makes), the sha256 of the reference it trained on, and where given the compilation
cache's entries before and after.

    python3 benchmarks/run_record.py OUT.json EXIT_CODE T0 COMMAND [CACHE_BEFORE CACHE_AFTER]
"""

import hashlib
import json
import sys
import time
from pathlib import Path

import jax

path, rc, t0, cmd = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
record = {"device": jax.devices()[0].device_kind, "exit_code": rc, "wall_s": round(time.time() - t0, 1), "command": cmd}
checkout = Path("CHECKOUT")
if checkout.is_file():
    record["commit"] = checkout.read_text().strip()
# the reference the command trained on (its first .npz argument), by content: a copy made from
# another file (gpu_checkout.sh PAIR:REFERENCE) says which one it was
ref = next((a for a in cmd.split() if a.endswith(".npz")), None)
if ref is not None and Path(ref).is_file():
    record["reference_sha256"] = hashlib.sha256(Path(ref).read_bytes()).hexdigest()
if len(sys.argv) == 7:
    record["compilation_cache_entries"] = [int(sys.argv[5]), int(sys.argv[6])]
with open(path, "w") as f:
    json.dump(record, f, indent=1)
