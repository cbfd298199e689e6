"""How long the work around one step takes: generation from scratch, simulations, batches of
runs, certificates (wall clock, on the machine's cores)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from ncsgs.certify.certificate import certify
from ncsgs.pool import WorkerPool, cores
from ncsgs.runtime import Library
from ncsgs.simulation.closed_loop import simulate
from ncsgs.simulation.network import RandomDelay
from ncsgs.simulation.plant import NonlinearPlant
from ncsgs.simulation.scenarios import ramp, summary
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import ce152

#: derive + verify + synthesis + generate of a plant, timed in a fresh interpreter
_GENERATION = """import time; t0 = time.perf_counter()
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import get_plant
from ncsgs.symbolic import verify
from ncsgs.symbolic.derive import derivation
from ncsgs.symbolic.designs import REGISTRY
from ncsgs.synthesis.store import tables
from ncsgs.codegen.generate import generate
m = Model(get_plant({plant!r})); t1 = time.perf_counter()
derivation(m); t2 = time.perf_counter()
assert all(r.ok for r in verify.run(m)); t3 = time.perf_counter()
tabs = {{d.synthesis(m.spec).name: tables(m, d.synthesis(m.spec), fresh=True)
        for d in REGISTRY if d.tabulated(m.spec)}}
t4 = time.perf_counter()
generate(m, tables=tabs); t5 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)
"""


def generation_seconds(plant: str) -> dict:
    """derive + verify + synthesis + generate from scratch: a fresh interpreter and an empty
    cache; every synthesis' SDPs are solved (not read from the committed tables)."""
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([sys.executable, "-c", _GENERATION.format(plant=plant)],
                             capture_output=True, text=True, check=True,
                             env={**os.environ, "NCSGS_CACHE": cache})
    setup, derive, verify_, synth, gen = map(float, out.stdout.split())
    return {"import+model": setup, "derive": derive, "verify": verify_, "synthesis": synth,
            "generate": gen, "total": setup + derive + verify_ + synth + gen}


#: per-process model, library and plant of the batch workers (built on first use)
_WORKER: dict = {}


def _setup(substeps=20):
    cache = _WORKER
    if "model" not in cache:
        cache["model"] = Model(ce152())
        cache["lib"] = Library("ce152")
        cache["plant"] = NonlinearPlant(cache["model"].plant, cache["model"].spec.T, substeps)
    return cache


def _one_run(seed, substeps=20, duration=10.0):
    cache = _setup(substeps)
    m = cache["model"]
    res = simulate(m, registry.TV, ramp(), duration, RandomDelay(0.0, 0.9 * m.spec.T, seed),
                   library=cache["lib"], plant=cache["plant"])
    return summary(res)["max_error"]


def run_batch(seeds, backend="process", workers=None, progress=None):
    """The largest ramp error of a 10 s random-delay run for every seed: 'serial', 'process'
    (every core) or 'dask'.

    'dask' uses a ``distributed`` LocalCluster (a real cluster for large sweeps): the same
    function is mapped, nothing is scheduled by hand.
    """
    seeds = list(seeds)
    if backend in ("serial", "process"):
        _setup()                  # here, before the fork: the workers start with it built
        n = 1 if backend == "serial" else (workers or cores())
        out = []
        with WorkerPool(n) as pool:
            for v in pool.map(_one_run, seeds, chunksize=max(1, len(seeds) // (4 * n))):
                out.append(v)
                if progress:
                    progress(1)
        return out
    if backend == "dask":
        from distributed import Client, LocalCluster      # optional: ncsgs[cluster]
        with LocalCluster(n_workers=workers or cores(), threads_per_worker=1,
                          processes=True, dashboard_address=None) as cluster, Client(cluster) as client:
            return client.gather(client.map(_one_run, seeds))
    raise ValueError(f"backend must be 'serial', 'process' or 'dask', got {backend!r}")


def sim_throughput(substeps=40):
    """Samples per second of the closed loop (nonlinear CE152, tv, random delays), the
    compiled loop and the Python reference side by side on the same 10 s run, each after a
    run that warms it."""
    m = Model(ce152())
    lib = Library("ce152")
    plant = NonlinearPlant(m.plant, m.spec.T, substeps)
    out = {"substeps": substeps}
    for backend, repeat in (("c", 20), ("python", 2)):
        def run(seed):
            simulate(m, registry.TV, lambda t: 0.5 + 0 * t, 10.0,
                     RandomDelay(0, 0.9 * m.spec.T, seed + 1), library=lib, plant=plant,
                     backend=backend)
        run(repeat)                  # warm: what is made on a first run is not the loop's cost
        t0 = time.perf_counter()
        for seed in range(repeat):
            run(seed)
        wall = (time.perf_counter() - t0) / repeat
        key = "" if backend == "c" else "_python"
        out[f"wall_10s_s{key}"], out[f"samples_per_s{key}"] = wall, 1000 / wall
    out["ratio"] = out["samples_per_s"] / out["samples_per_s_python"]
    return out


def certify_seconds() -> dict:
    """Wall time of ``ncsgs certify`` for each design on its documented range (21 alphas and
    the 20 midpoints, all cores), with the verdict."""
    model = Model(ce152())
    out = {}
    for d in registry.REGISTRY:
        if d.delays is None or not d.has_step:
            continue
        tau = (d.delays[0] * model.spec.T, d.delays[1] * model.spec.T)
        t0 = time.perf_counter()
        cert = certify(model, d, tau, 21, cache=False)     # the solves, not the store
        ups = [r.rho_upper for r in cert.results + cert.dense]
        out[d.name] = {"tau": list(tau), "wall_s": time.perf_counter() - t0,
                       "certified": cert.certified, "alphas": len(ups),
                       "rho_upper_max": None if None in ups else max(ups),
                       "rho_lower_max": max(r.rho_lower for r in cert.results)}
    return out
