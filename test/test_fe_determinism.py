"""The FE gives the same bits whether a process compiled its kernels or loaded them from numba's
on-disk cache, on 1 or 2 threads, and whichever copy of a kernel it happens to run.

numba compiles a kernel once on its own and again, re-optimised, inside the module of every
caller; which copy a call reaches depends on what the process compiled and what it loaded, and
in what order. With fast-math flags the copies computed different last bits (an FMA fused in
one and not in the other: ~1e-13 N in the cutting force); without them, IEEE arithmetic leaves
the optimiser no freedom over the results. Here: the element kernel (the parallel kernel over
the vectorised blocks) in a subprocess with an empty cache (compiles), twice more loading that
cache (2 and 1 threads; once with the blocks' own copy called first), and in this process."""
import importlib
import inspect
import json
import os
import pkgutil
import subprocess
import sys


import corneal_cut_sim.fe

_SCRIPT = r"""
import hashlib, json, sys
import numba
import numpy as np
from corneal_cut_sim.fe import element_kernel as ek
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, build_model


def digest(blocks_first=False):
    m = build_model(box_mesh(6, 6, 6, (1e-3, 1e-3, 1e-3)), CorneaMaterial(), Loads()).arrays
    ne = m.conn.shape[0]
    rng = np.random.default_rng(7)
    xs = [m.X + 5e-6 * rng.standard_normal(m.X.shape) for _ in range(3)]  # strains ~3 %
    v = 1e-3 * rng.standard_normal(m.X.shape)
    out = [np.zeros((ne, 8, 3)), np.tile(np.eye(3).ravel(), (ne, 1, 1)), np.zeros(ne),
           np.zeros(ne), np.zeros(ne), np.full(ne, np.inf), np.zeros(ne), np.full(ne, -1.0)]
    alive = np.ones(ne, np.uint8)
    if blocks_first:  # the blocks' own compiled copy is the first this process loads
        tmp = [a.copy() for a in out]
        ek._blocks(0, m.elem_blocks.shape[0], m.X, m.conn, m.elem_blocks, m.params, m.eps_f,
                   np.inf, xs[0], v, 1e-7, alive, *tmp)
    h = hashlib.sha256()
    rets = []
    for x in xs:  # the frames warm-start the next call
        r = ek.element_forces(m.X, m.conn, m.dndx, m.wdet, m.gamma, m.hg_scale, m.char_len,
                              m.rho_e, m.params, m.eps_f, m.elem_blocks, True, x, v, 1e-7,
                              alive, *out)
        rets.append([float(r[0]).hex(), int(r[1]), int(r[2]), float(r[3]).hex()])
        for a in out:
            h.update(a.tobytes())
    return {"digest": h.hexdigest(), "returns": rets, "threads": numba.get_num_threads(),
            "fe_max": float(np.abs(out[0]).max())}


if __name__ == "__main__":
    print("RESULT " + json.dumps(digest(blocks_first=sys.argv[1] == "1")))
"""


def _run(cache, threads, blocks_first=False):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), NUMBA_NUM_THREADS=str(threads),
               NUMBA_DEBUG_CACHE="1")
    out = subprocess.run([sys.executable, "-c", _SCRIPT, "1" if blocks_first else "0"], env=env,
                         capture_output=True, text=True, timeout=600, check=True).stdout
    lines = out.splitlines()
    res = json.loads(next(ln for ln in lines if ln.startswith("RESULT "))[7:])
    res["saved"] = any(ln.startswith("[cache] data saved") and "element_forces" in ln
                       for ln in lines)
    res["loaded"] = any(ln.startswith("[cache] data loaded") and "element_forces" in ln
                        for ln in lines)
    return res


def test_compiled_cached_and_in_process_kernels_bit_identical(tmp_path):
    cache = tmp_path / "numba_cache"
    fresh = _run(cache, 2)
    assert fresh["saved"] and not fresh["loaded"]  # compiled here, and written to the cache
    cached = _run(cache, 2)
    assert cached["loaded"] and not cached["saved"]  # loaded from it
    one = _run(cache, 1, blocks_first=True)
    assert one["loaded"] and one["threads"] == 1 and fresh["threads"] == 2
    ns = {"__name__": "in_process"}
    exec(_SCRIPT, ns)
    here = ns["digest"]()
    assert 1e-6 < fresh["fe_max"] < 1e3  # finite forces of a strained mesh (N)
    for other in (cached, one, here):
        assert other["digest"] == fresh["digest"]
        assert other["returns"] == fresh["returns"]  # critical step, inversions, hourglass energy


def test_fe_kernels_have_no_fast_math():
    """No FE kernel takes fast-math flags: each would let LLVM change results by context."""
    checked = 0
    for info in pkgutil.iter_modules(corneal_cut_sim.fe.__path__):
        mod = importlib.import_module(f"corneal_cut_sim.fe.{info.name}")
        for name, obj in inspect.getmembers(mod):
            opts = getattr(obj, "targetoptions", None)
            if opts is None or getattr(obj, "__module__", None) != mod.__name__:
                continue
            checked += 1
            assert not opts.get("fastmath"), f"{mod.__name__}.{name}: fastmath={opts['fastmath']}"
    assert checked > 30

