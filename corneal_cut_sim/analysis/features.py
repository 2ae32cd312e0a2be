"""PQRST features of a keratome insertion force curve (paper Fig. 4-5, 8).

P: peak before puncture; P->Q: drop on puncture; Q->R: near-constant cutting force ("cutting
force" = its mean) until full blade width; R->S: steady fall while the blade passes; T: back to
zero. Inputs are a sampled curve: time (s), tip insertion from first contact (m) and the axial
force (N, positive resisting insertion).

Rules (thresholds are arguments with these defaults):
* onset: first sample with force >= onset_n (default 5 mN);
* P, Q: among the local maxima above 30 % of the largest force, P is the one with the largest relative drop to the following
  minimum within `drop_window_m` of insertion (Q), where Q is an interior minimum of that window
  and the force levels off after it (mean over the next window >= 95 % of F_Q), so the final
  decline is not taken for a puncture. A drop below `min_drop` (3 %) means no puncture;
* R: the force leaves `plateau_band` (15 %) of its running mean from Q for good (three samples
  in a row); R is then pulled back to the last sample at the plateau level (mean - max(2 std,
  1 %), iterated); the plateau is Q..R;
* S: first sample after R with force <= s_fraction (20 %) of the plateau mean;
* T: first sample after S with force <= onset_n.
The curve has the PQRST shape when all five exist in order and the plateau Q-R spans at least
`min_plateau_m` (0.3 mm) of insertion.

:func:`features_of` adds the cutting force (mean from Q to full width) to these for a trace;
validate, calibrate and the replay summary all use it, and :func:`describe_features` is the
text the replay prints.
"""
import math
from dataclasses import asdict, dataclass

import numpy as np

#: defaults of the rules above: onset force N, smallest puncture drop, plateau band, S level
ONSET_N = 5e-3
MIN_DROP = 0.03
PLATEAU_BAND = 0.15
S_FRACTION = 0.2
MIN_PLATEAU_M = 0.3e-3
#: insertion of full blade width (m): the paper's R, config/paper_targets.yaml
FULL_WIDTH_M = 1.6e-3


@dataclass
class PQRST:
    """Features; times in s, insertions in m, forces in N, drop as a fraction. NaN if absent."""

    onset_time_s: float
    onset_insertion_m: float
    peak_force_n: float
    peak_time_s: float
    peak_insertion_m: float
    q_force_n: float
    q_time_s: float
    q_insertion_m: float
    drop_fraction: float
    plateau_force_n: float
    r_time_s: float
    r_insertion_m: float
    s_time_s: float
    t_time_s: float
    has_pqrst: bool

    def as_dict(self):
        return asdict(self)


def _nan_result():
    nan = float("nan")
    return PQRST(nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, False)


def extract_pqrst(time_s, insertion_m, force_n, onset_n=ONSET_N, drop_window_m=0.3e-3,
                  min_drop=MIN_DROP, plateau_band=PLATEAU_BAND, s_fraction=S_FRACTION,
                  min_plateau_m=MIN_PLATEAU_M):
    """PQRST features of one curve (arrays of equal length n). See the module docstring."""
    t = np.asarray(time_s, dtype=float)
    x = np.asarray(insertion_m, dtype=float)
    f = np.asarray(force_n, dtype=float)
    if not (t.shape == x.shape == f.shape and t.ndim == 1):
        raise ValueError("time, insertion and force must be 1-D arrays of equal length")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x)) and np.all(np.isfinite(f))):
        raise ValueError("force curve contains NaN or Inf")
    out = _nan_result()
    above = np.flatnonzero(f >= onset_n)
    if above.size == 0:
        return out
    i0 = above[0]
    out.onset_time_s, out.onset_insertion_m = float(t[i0]), float(x[i0])
    # candidate peaks: local maxima after onset
    interior = np.arange(max(i0, 1), len(f) - 1)
    peaks = interior[(f[interior] >= f[interior - 1]) & (f[interior] > f[interior + 1])]
    monotone = bool(np.all(np.diff(x) >= 0))

    def window_end(i):
        return int(np.searchsorted(x, x[i] + drop_window_m, side="right")) if monotone else len(f)

    best, ip, iq = 0.0, -1, -1
    for i in peaks:
        j_end = window_end(i)
        if j_end - i < 3:
            continue
        j = i + int(np.argmin(f[i:j_end]))
        drop = (f[i] - f[j]) / f[i] if f[i] > 0 else 0.0
        # a puncture, not the final decline: the minimum is interior and the force levels off
        # after it (mean over the next window at least 95 % of the minimum)
        after = f[j:max(window_end(j), j + 2)]
        if (drop > best and j < j_end - 1 and after.mean() >= 0.95 * f[j]
                and f[i] >= 0.3 * f.max()):
            best, ip, iq = drop, int(i), int(j)
    if ip < 0 or best < min_drop:
        return out
    out.peak_force_n, out.peak_time_s, out.peak_insertion_m = float(f[ip]), float(t[ip]), float(x[ip])
    out.q_force_n, out.q_time_s, out.drop_fraction = float(f[iq]), float(t[iq]), float(best)
    out.q_insertion_m = float(x[iq])
    # plateau Q..R: force within the band of the running mean from Q
    csum = np.cumsum(f[iq:])
    run_mean = csum / np.arange(1, len(csum) + 1)
    inside = np.abs(f[iq:] - run_mean) <= plateau_band * run_mean
    outside = np.flatnonzero(~inside)
    # R: last sample before the force leaves the band for good (three consecutive samples)
    ir = len(f) - 1
    for k in outside:
        if k + 3 <= len(inside) and not inside[k:k + 3].any():
            ir = iq + k - 1
            break
    if ir <= iq:
        return out
    # the band lets the start of the fall in: pull R back to the last sample at the plateau level
    for _ in range(3):
        seg = f[iq:ir + 1]
        level = seg.mean() - max(2.0 * seg.std(), 0.01 * seg.mean())
        ir = iq + int(np.flatnonzero(seg >= level)[-1])
    plateau = float(f[iq:ir + 1].mean())
    out.plateau_force_n, out.r_time_s, out.r_insertion_m = plateau, float(t[ir]), float(x[ir])
    after_r = np.flatnonzero(f[ir:] <= s_fraction * plateau)
    if after_r.size:
        i_s = ir + after_r[0]
        out.s_time_s = float(t[i_s])
        after_s = np.flatnonzero(f[i_s:] <= onset_n)
        if after_s.size:
            out.t_time_s = float(t[i_s + after_s[0]])
    out.has_pqrst = bool(np.isfinite(out.s_time_s) and np.isfinite(out.t_time_s)
                         and out.peak_time_s < out.q_time_s < out.r_time_s < out.s_time_s <= out.t_time_s
                         and out.r_insertion_m - out.q_insertion_m >= min_plateau_m)
    return out


def window_mean_force(insertion_m, force_n, start_m, end_m):
    """Mean force (N) over the samples with start_m <= insertion <= end_m (m); NaN if none."""
    x = np.asarray(insertion_m, dtype=float)
    f = np.asarray(force_n, dtype=float)
    sel = (x >= start_m) & (x <= end_m)
    return float(f[sel].mean()) if sel.any() and end_m > start_m else float("nan")


def cutting_start_m(trace, feats):
    """Insertion (m) where the cutting phase starts: at Q, or at the onset if no puncture was
    found; NaN if the blade never met the tissue. trace: a
    :class:`~corneal_cut_sim.scenario.trace.Trace`; feats: extract_pqrst's dict for it."""
    t0 = feats["q_time_s"] if math.isfinite(feats["q_time_s"]) else feats["onset_time_s"]
    return (float(np.interp(t0, trace.time_s, trace.insertion_m)) if math.isfinite(t0)
            else float("nan"))


def features_of(trace, full_width_at_m=FULL_WIDTH_M):
    """PQRST features (dict, as PQRST.as_dict) of a trace's axial force
    (:class:`~corneal_cut_sim.scenario.trace.Trace`), plus 'cutting_force_n': the mean axial
    force from Q (from the onset if no puncture was found) to the insertion of full blade width
    (the paper's Q-R "cutting force", R being full width), which stays defined when the curve
    has no flat plateau. The one definition validate, calibrate and the replay summary use."""
    x, f = trace.insertion_m, trace.axial_force_n
    feats = extract_pqrst(trace.time_s, x, f).as_dict()
    x0 = cutting_start_m(trace, feats)
    feats["cutting_force_n"] = (window_mean_force(x, f, x0, full_width_at_m)
                                if math.isfinite(x0) else float("nan"))
    return feats


def describe_features(feats, reached_m=math.inf, full_width_at_m=FULL_WIDTH_M):
    """Text lines of features_of's dict: each PQRST point found, or why it is absent.
    reached_m: the largest insertion of the curve (m); the cutting force is only stated for a
    curve that reaches full width."""
    def at(t_key, x=None):
        return f"t = {feats[t_key]:.3f} s" + ("" if x is None else f", insertion {x * 1e3:.3f} mm")

    ok = {k: math.isfinite(v) for k, v in feats.items() if isinstance(v, float)}
    if not ok["onset_time_s"]:
        return [f"onset   none: the axial force never reaches {ONSET_N * 1e3:g} mN"]
    lines = [f"onset   {at('onset_time_s', feats['onset_insertion_m'])} (force >= "
             f"{ONSET_N * 1e3:g} mN)"]
    if ok["peak_force_n"]:
        lines += [f"P       {feats['peak_force_n']:.4f} N at "
                  f"{at('peak_time_s', feats['peak_insertion_m'])} (puncture peak)",
                  f"Q       {feats['q_force_n']:.4f} N at "
                  f"{at('q_time_s', feats['q_insertion_m'])}: drop P->Q "
                  f"{feats['drop_fraction'] * 100:.1f} %"]
    else:
        lines.append(f"P, Q    none: no drop of {MIN_DROP * 100:g} % or more after a peak "
                     "(no puncture)")
    if ok["plateau_force_n"]:
        lines.append(f"plateau {feats['plateau_force_n']:.4f} N from Q to R, over "
                     f"{(feats['r_insertion_m'] - feats['q_insertion_m']) * 1e3:.3f} mm")
        lines.append(f"R       {at('r_time_s', feats['r_insertion_m'])} (end of the plateau)")
        lines.append("S       " + (f"{at('s_time_s')} (force <= {S_FRACTION * 100:g} % of the "
                                    "plateau)" if ok["s_time_s"] else "none: the force stays up"))
        if ok["s_time_s"]:
            lines.append("T       " + (f"{at('t_time_s')} (force back below "
                                        f"{ONSET_N * 1e3:g} mN)" if ok["t_time_s"] else
                                        "none: the force does not return to zero"))
    elif ok["peak_force_n"]:
        lines.append(f"plateau none: the force does not stay within {PLATEAU_BAND * 100:g} % of "
                     "its running mean after Q (no R, S, T)")
    if ok["cutting_force_n"] and reached_m >= full_width_at_m:
        lines.append(f"cutting force {feats['cutting_force_n']:.4f} N (mean from "
                     f"{'Q' if ok['q_time_s'] else 'the onset'} to full width at "
                     f"{full_width_at_m * 1e3:.2f} mm)")
    elif ok["cutting_force_n"]:
        lines.append(f"cutting force n/a: the insertion ends at {reached_m * 1e3:.3f} mm, "
                     f"before full width at {full_width_at_m * 1e3:.2f} mm")
    lines.append(f"PQRST shape {'yes' if feats['has_pqrst'] else 'no'} (P, Q, R, S, T in order, "
                 f"plateau >= {MIN_PLATEAU_M * 1e3:g} mm)")
    return lines
