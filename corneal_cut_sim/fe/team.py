"""A team of two threads for one advance call: one parallel region instead of two per step.

On the 2-core machine each of numba's parallel regions costs the wake of a passive OpenMP
worker, about 22 us, and a step of the node's model had two (the element forces; the assembly
beside the contact) in about 280 us. So :func:`stepper.advance` opens one region for the whole
call: the thread that arrives first leads and runs the step loop; the other helps. Where the
step has parallel work the leader posts a job, a few independent items (the element kernel's
runs, or the assembly and the contact), works on it too, and waits until every item it did not
take itself is done. The helper polls for jobs in between: spinning briefly (``pause``), then
giving its core away at each poll (``sched_yield``), so that another process on the machine or
the node's executor runs; nothing waits for it. Items go to whoever claims them first, so a
helper that is late (descheduled, or never started: one thread, a threading layer that runs the
region's iterations one after the other) leaves them all to the leader, which never waits for a
thread that has not claimed an item. Each item writes its own results, and the leader combines
them in item order: the same bits whoever ran what.

The job word packs (job number, kind, the items left) into one int64 that both threads read
atomically and claim from by compare-and-swap, the leader from the front and the helper from
the back: a claim of a finished job's item fails. The
atomics are LLVM's (acquire, release and sequentially consistent read-modify-write), so the
items' plain writes are visible to the leader once it has seen them done.
"""
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from corneal_cut_sim.fe.element_kernel import failure_stress, one_point_run, one_point_runs

# fields of the control array (int64), one 64-byte line apart: no false sharing between them
ROLE = 0      # fetch-and-add: the first to take it (0) leads
WORD = 8      # the job word: job << 32 | kind << 16 | first item left << 8 | last left + 1
DONE = 16     # items of the current job done
STOP = 24     # 1: the leader has finished the call
FAULT = 32    # 1: an item raised on the helper
ON = 40       # 1: the stepper posts jobs (else it calls the parallel kernels)
_NCTL = 48
#: most items in a job, and rows of the results
MAX_ITEMS = 32
#: the job kinds run here: the element kernel's runs on the state, and on the probe's scratch
ELEMENTS = 1
PROBE = 2
#: polls spent spinning before each further poll gives the core away
SPIN_POLLS = 2000


def _item_pointer(context, builder, signature, args):
    """The pointer to arr[i] of an intrinsic's first two arguments (arr, i)."""
    ary = context.make_array(signature.args[0])(context, builder, args[0])
    return cgutils.get_item_pointer(context, builder, signature.args[0], ary, [args[1]])


@intrinsic
def atomic_load(typingctx, arr, i):
    """arr[i] (int64), read with acquire order."""
    sig = types.int64(arr, i)

    def codegen(context, builder, signature, args):
        ptr = _item_pointer(context, builder, signature, args)
        return builder.load_atomic(ptr, "acquire", 8)
    return sig, codegen


@intrinsic
def atomic_store(typingctx, arr, i, val):
    """arr[i] <- val (int64), written with release order."""
    sig = types.void(arr, i, val)

    def codegen(context, builder, signature, args):
        ptr = _item_pointer(context, builder, signature, args)
        builder.store_atomic(args[2], ptr, "release", 8)
        return context.get_dummy_value()
    return sig, codegen


@intrinsic
def atomic_add(typingctx, arr, i, val):
    """arr[i] += val (int64) atomically; returns the old value."""
    sig = types.int64(arr, i, val)

    def codegen(context, builder, signature, args):
        ptr = _item_pointer(context, builder, signature, args)
        return builder.atomic_rmw("add", ptr, args[2], "seq_cst")
    return sig, codegen


@intrinsic
def compare_swap(typingctx, arr, i, old, new):
    """arr[i] <- new if it holds old (int64), atomically; returns whether it did."""
    sig = types.boolean(arr, i, old, new)

    def codegen(context, builder, signature, args):
        ptr = _item_pointer(context, builder, signature, args)
        pair = builder.cmpxchg(ptr, args[2], args[3], "seq_cst", "seq_cst")
        return builder.extract_value(pair, 1)
    return sig, codegen


@intrinsic
def _pause(typingctx):
    sig = types.void()

    def codegen(context, builder, signature, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), []),
                                            "llvm.x86.sse2.pause")
        builder.call(fn, [])
        return context.get_dummy_value()
    return sig, codegen


@intrinsic
def _sched_yield(typingctx):
    sig = types.int32()

    def codegen(context, builder, signature, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(32), []),
                                            "sched_yield")
        return builder.call(fn, [])
    return sig, codegen


@njit(cache=True)
def backoff(polls):
    """The wait after a poll that found nothing: spin (pause) for SPIN_POLLS polls, then give
    the core away at each (sched_yield)."""
    if polls < SPIN_POLLS:
        _pause()
    else:
        _sched_yield()


@njit(cache=True)
def new_team(n_blocks=0):
    """(ctl (_NCTL,) int64, res (MAX_ITEMS, 8) float64 the items' results, args (8,) float64
    the job's scalars, sums (n_blocks, 8) float64 the sums of the blocks of a blocked nodal
    pass), zeroed: no job yet, jobs off."""
    return (np.zeros(_NCTL, np.int64), np.zeros((MAX_ITEMS, 8)), np.zeros(8),
            np.zeros((n_blocks, 8)))



@njit(cache=True)
def post(ctl, kind, n_items):
    """The leader posts a job of n_items (<= MAX_ITEMS) of a kind; returns its number. The
    job's scalars (args) must be written before."""
    job = (atomic_load(ctl, WORD) >> 32) + 1
    atomic_store(ctl, DONE, 0)
    atomic_store(ctl, WORD, (job << 32) | (kind << 16) | n_items)
    return job


@njit(cache=True)
def claim(ctl, job, front):
    """Claim an item of job: the first one left (front: the leader) or the last one (the
    helper), so that each thread meets mostly the same items, and their data, from step to
    step. Returns it, or -1 when the job has none left (or is not the current one)."""
    while True:
        w = atomic_load(ctl, WORD)
        if (w >> 32) != job:
            return -1
        lo = (w >> 8) & 255
        hi = w & 255  # the items left: lo .. hi - 1
        if lo >= hi:
            return -1
        if front:
            if compare_swap(ctl, WORD, w, w + 256):
                return lo
        elif compare_swap(ctl, WORD, w, w - 1):
            return hi - 1


@njit(cache=True)
def finish(ctl):
    """One item done."""
    atomic_add(ctl, DONE, 1)


@njit(cache=True)
def wait_done(ctl, n_items):
    """The leader waits until all n_items of the current job are done."""
    polls = 0
    while atomic_load(ctl, DONE) < n_items:
        backoff(polls)
        polls += 1


@njit(cache=True)
def next_job(ctl, last):
    """The helper waits for a job after number last; returns its word, or -1 once the leader
    has stopped."""
    polls = 0
    while True:
        w = atomic_load(ctl, WORD)
        if (w >> 32) > last:
            return w
        if atomic_load(ctl, STOP) != 0:
            return -1
        backoff(polls)
        polls += 1


@njit(cache=True)
def element_item(m, d, team, kind, r):
    """Run r of the element kernel's runs: on the state (ELEMENTS; args[0] dt_prev s) or on
    the probe's scratch (PROBE; at d.gs_x if args[1] else d.x, dt_prev 0); its results
    (dt_min, inverted, first inverted, hourglass energy) into res[r]."""
    ctl, res, args, _ = team
    ne = m.conn.shape[0]
    nr = one_point_runs(ne)
    fail = failure_stress(m.params, not m.has_cut)
    if kind == ELEMENTS:
        dtb, nib, fib, ehb = one_point_run(
            r, nr, m.X, m.conn, m.elem_blocks, m.params, m.eps_f, fail, d.x, d.v, args[0],
            d.alive, d.fe, d.frames, d.e_int, d.e_strain, d.sig_vm, d.dt_e, d.dmg, d.eps0)
    else:
        x = d.gs_x if args[1] != 0.0 else d.x
        g = d.gs_elem
        dtb, nib, fib, ehb = one_point_run(
            r, nr, m.X, m.conn, m.elem_blocks, m.params, m.eps_f, fail, x, d.v, 0.0,
            d.alive, d.gs_fe, d.gs_frames, g[0], g[1], g[2], g[3], g[4], g[5])
    res[r, 0], res[r, 1], res[r, 2], res[r, 3] = dtb, nib, fib, ehb


@njit(cache=True)
def element_job(m, d, team, kind, dt_prev, at_probe):
    """The leader's element forces as a job (see element_item; at_probe: the probe at d.gs_x):
    posts the runs, works on them, waits, and combines the runs' results in run order as
    element_kernel's parallel loop does. Returns (dt_min, inverted, first inverted, hourglass
    energy)."""
    ctl, res, args, _ = team
    ne = m.conn.shape[0]
    nr = one_point_runs(ne)
    args[0] = dt_prev
    args[1] = 1.0 if at_probe else 0.0
    job = post(ctl, kind, nr)
    while True:
        r = claim(ctl, job, True)
        if r < 0:
            break
        element_item(m, d, team, kind, r)
        finish(ctl)
    wait_done(ctl, nr)
    dt_min = np.inf
    n_inv = 0
    first_inv = ne
    e_hg = 0.0
    for r in range(nr):
        dt_min = min(dt_min, res[r, 0])
        n_inv += int(res[r, 1])
        first_inv = min(first_inv, int(res[r, 2]))
        e_hg += res[r, 3]
    return dt_min, n_inv, first_inv, e_hg
