"""Train the example policy: cross-entropy search over a linear policy on `transit` (docs/gym.md).

    .venv/bin/python examples/policy/train.py [--generations 40] [--population 32] [--out examples/policy]

Writes, atomically, transit.npz (the policy: bench's dependency-free format), transit.onnx (the same
function in ONNX, through onnxruntime) and transit.toml (a gains file naming the policy, for
`bench run --controller policy --gains examples/policy/transit.toml` and
`bench leaderboard --controller policy --gains examples/policy/transit.toml`). The suite is remus
(Prestero's REMUS, its actuators and noise), the case transit (out and back with a 30 s U-turn, 120 s),
the disturbances none and current-0.3 drawn per episode; a few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from bench.gym.cem import train_cem
from bench.controllers.policy import file_sha256, mlp_to_onnx, save_npz


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--generations", type=int, default=40)
    p.add_argument("--population", type=int, default=32)
    p.add_argument("--elite", type=int, default=6)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, help="s (default: the case's, 120 s)")
    p.add_argument("--out", type=Path, default=Path(__file__).resolve().parent)
    a = p.parse_args(argv)
    env = dict(suite="remus", case="transit", disturbance=["none", "current-0.3"])
    if a.duration is not None:
        env["duration"] = a.duration
    t0, c0 = time.perf_counter(), time.process_time()
    res = train_cem(a.generations, a.population, a.elite, a.seed,
                    progress=lambda g, m, b: print(f"generation {g:3d}: mean's return {m:9.3f}, best {b:9.3f}",
                                                   flush=True), **env)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    pol = res.policy
    npz = save_npz(a.out / "transit.npz", pol.W, pol.b, pol.action_scale, pol.obs_mean, pol.obs_scale, pol.horizons,
                   pol.sample_period, pol.activation)
    onnx_path = mlp_to_onnx(pol, a.out / "transit.onnx")
    provenance = {"method": "cross-entropy search, linear policy (bench.gym.cem)", "suite": "remus",
                  "case": "transit", "disturbances": "none, current-0.3", "generations": a.generations,
                  "population": a.population, "elite": a.elite, "seed": a.seed,
                  "episodes": a.generations * a.population * len(env["disturbance"]),
                  "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
                  "first_return": round(res.history[0], 4), "final_return": round(res.history[-1], 4),
                  "sha256": file_sha256(npz)}
    toml = ["# The example policy (examples/policy/train.py): a gains file naming the policy file.",
            'controller = "policy"', "", "[gains]", 'file = "transit.npz"   # relative to this file', "", "[tune]"]
    toml += [f"{k} = {json.dumps(v)}" for k, v in provenance.items()]
    tmp = a.out / ".transit.toml.tmp"
    tmp.write_text("\n".join(toml) + "\n")
    tmp.replace(a.out / "transit.toml")
    print(f"wrote {npz}, {onnx_path}, {a.out / 'transit.toml'}: return {res.history[0]:.3f} -> {res.history[-1]:.3f} "
          f"in {wall:.0f} s wall, {cpu:.0f} s CPU")
    return 0


if __name__ == "__main__":
    sys.exit(main())
