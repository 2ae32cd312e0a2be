"""The sweeps' unit of work: one insertion of a scenario, a plain function of its task.

:func:`run_insertion` runs on whichever worker the executor picks and returns arrays (the
Trace) and, if asked, the run's rerun recording as bytes: a worker writes only to its own
scratch folder (removed before it returns), the calling process writes the outputs
(recording.RunRecordings.store). In the calling process itself (``RecordSpec.path``) the
recording goes straight to its file, so a run that fails keeps what was recorded.
"""
import os
import shutil
import tempfile
from dataclasses import dataclass

from corneal_cut_sim.scenario import insertion


@dataclass(frozen=True)
class RecordSpec:
    """A run's rerun recording: name (its file stem and recording id), title, iop_pa (Pa) to
    annotate, mesh_rate_hz; path: the .rrd to write directly (calling process only), else the
    recording comes back as bytes if file; spawn: also stream to a viewer on this host."""

    name: str
    title: str = ""
    iop_pa: float = None
    mesh_rate_hz: float = 20.0
    path: str = None
    file: bool = True
    spawn: bool = False


@dataclass(frozen=True)
class InsertionTask:
    """One insertion: cfg (InsertionConfig), record (RecordSpec or None), progress: show a
    per-sample bar (calling process only), labelled desc."""

    cfg: object
    record: RecordSpec = None
    progress: bool = False
    desc: str = "run"


@dataclass
class InsertionResult:
    """trace (Trace), breach_time_s (s, NaN if no puncture), rrd (bytes of the recording or
    None), recording_error (str or None), samples and mesh_frames recorded, warnings."""

    trace: object
    breach_time_s: float
    rrd: bytes = None
    recording_error: str = None
    samples: int = 0
    mesh_frames: int = 0
    warnings: tuple = ()


def _recorder(spec, scratch):
    from corneal_cut_sim.recording import APPLICATION_ID, Recorder
    path = spec.path or (os.path.join(scratch, f"{spec.name}.rrd") if spec.file else None)
    return Recorder(path, spawn=spec.spawn, mesh_rate_hz=spec.mesh_rate_hz, title=spec.title,
                    iop_pa=spec.iop_pa, recording_id=f"{APPLICATION_ID}/{spec.name}")


def run_insertion(task):
    """The :class:`InsertionResult` of one :class:`InsertionTask`."""
    from corneal_cut_sim import progress
    ins = insertion.Insertion(task.cfg)
    bar = progress.bar(sum(ins.sample_counts()) + 1, task.desc, unit="sample") \
        if task.progress else None
    spec, rec, scratch = task.record, None, None
    if spec is not None:
        if spec.path is None and spec.file:
            scratch = tempfile.mkdtemp(prefix="corneal_cut_sim-run-")
        rec = _recorder(spec, scratch)
    try:
        trace = ins.run(progress=bar.update if bar is not None else None,
                        on_sample=rec.on_sample if rec is not None else None)
        out = InsertionResult(trace, ins.breach_time_s)
        if rec is not None:
            out.recording_error = rec.close()
            out.samples, out.mesh_frames, out.warnings = rec.samples, rec.mesh_frames, \
                tuple(rec.warnings)
            if out.recording_error is None and scratch is not None:
                with open(rec.path, "rb") as fh:
                    out.rrd = fh.read()
        return out
    finally:
        if rec is not None:
            rec.close()  # idempotent: a failed run keeps a direct recording's samples so far
        if bar is not None:
            bar.close()
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
