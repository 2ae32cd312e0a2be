"""Matplotlib figures (PNG): force curves of one run (`simulate --plot`), the validation grid
(`validate`: one panel per velocity, one curve per IOP, as the paper's Fig. 4/5/8), and a 3-D
render of the stressed surface on the recording's colour scale. Only the figure code lives here."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap, LogNorm  # noqa: E402

from corneal_cut_sim import colour_scale  # noqa: E402
from corneal_cut_sim.analysis.features import extract_pqrst  # noqa: E402
from corneal_cut_sim.scenario.trace import Trace  # noqa: E402
from corneal_cut_sim.units import PA_PER_MMHG, pa_to_mmhg  # noqa: E402

X_LABEL = "tip insertion from first contact [mm]"
T_LABEL = "time [s]"
F_LABEL = "axial force on the keratome [N]"
#: marker per PQRST point
POINT_MARKERS = {"P": "^", "Q": "v", "R": "s", "S": "D", "T": "o"}
REF_COLOUR = "tab:green"


def pqrst_points(t, x, f, feats):
    """{name: (time s, insertion m, force N)} of the PQRST points that were found."""
    out = {}
    times = {"P": feats.peak_time_s, "Q": feats.q_time_s, "R": feats.r_time_s,
             "S": feats.s_time_s, "T": feats.t_time_s}
    for name, tt in times.items():
        if np.isfinite(tt):
            ff = {"P": feats.peak_force_n, "Q": feats.q_force_n,
                  "R": feats.plateau_force_n}.get(name, float(np.interp(tt, t, f)))
            out[name] = (float(tt), float(np.interp(tt, t, x)), float(ff))
    return out


def _curve(trace, what="the curve"):
    """(time s, insertion m, axial force N) of a Trace; ValueError for anything else."""
    if not isinstance(trace, Trace):
        raise ValueError(f"{what} must be a Trace, got {type(trace).__name__}")
    return trace.time_s, trace.insertion_m, trace.axial_force_n


def _time_at_insertion(t, x, xi):
    """First time (s) the insertion reaches xi (m), or None."""
    k = np.flatnonzero(x >= xi)
    return float(t[k[0]]) if k.size else None


def plot_run(trace, path, title="", reference=None):
    """Force against insertion and against time, PQRST points marked, the paper's values as
    reference marks. Returns the PQRST features.

    trace: a :class:`~corneal_cut_sim.scenario.trace.Trace`; reference: optional dict (see
    :func:`corneal_cut_sim.paper.paper_reference`): 'full_width_at_m' (R's insertion, m),
    'plateau_n' (cutting force, N) or 'plateau_range_n' ((low, high) N, over 15-18 mmHg),
    'drop_fraction' ((F_P - F_Q) / F_P).
    """
    t, x, f = _curve(trace)
    feats = extract_pqrst(t, x, f)
    pts = pqrst_points(t, x, f, feats)
    ref = reference or {}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8), layout="constrained")
    for ax, use_x, label in ((axes[0], True, X_LABEL), (axes[1], False, T_LABEL)):
        absc = x * 1e3 if use_x else t
        ax.plot(absc, f, color="tab:blue", lw=1.5, label="simulated axial force")
        ax.axhline(0.0, color="0.6", lw=0.8)
        for name, (tt, xx, ff) in pts.items():
            a = xx * 1e3 if use_x else tt
            ax.plot(a, ff, POINT_MARKERS[name], color="tab:red", ms=6, mec="k", mew=0.6)
            ax.annotate(name, (a, ff), textcoords="offset points", xytext=(4, 6), fontsize=10)
        if "plateau_n" in ref:
            ax.axhline(ref["plateau_n"], color=REF_COLOUR, ls="--", lw=1.2,
                       label=f"paper: cutting force (Q-R) {ref['plateau_n']:.3f} N")
        elif "plateau_range_n" in ref:
            lo, hi = ref["plateau_range_n"]
            ax.axhspan(lo, hi, color=REF_COLOUR, alpha=0.15, lw=0,
                       label=f"paper: cutting force {lo:.3f}-{hi:.3f} N (15-18 mmHg)")
        if "full_width_at_m" in ref:
            xr = ref["full_width_at_m"]
            a = xr * 1e3 if use_x else _time_at_insertion(t, x, xr)
            if a is not None:
                ax.axvline(a, color="tab:purple", ls=":", lw=1.2,
                           label=f"paper: R (full width) at {xr * 1e3:.1f} mm")
        if "drop_fraction" in ref and "P" in pts:
            tt, xx, ff = pts["P"]
            a = xx * 1e3 if use_x else tt
            w = 0.3 if use_x else 0.3e-3 / max(np.ptp(x) / max(np.ptp(t), 1e-12), 1e-12)
            ax.hlines(ff * (1 - ref["drop_fraction"]), a, a + w, color="tab:orange", lw=2.0,
                      label=f"paper: drop after P {ref['drop_fraction'] * 100:.1f} %")
        ax.set_xlabel(label)
        ax.set_ylabel(F_LABEL)
        ax.grid(alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncol=4,
               fontsize=8, frameon=False)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return feats


def iop_colours(iops_pa):
    """{iop Pa: colour}: one sequential colour per IOP over 15-18 mmHg (wider if needed)."""
    lo = min(min(iops_pa), 15 * PA_PER_MMHG)
    hi = max(max(iops_pa), 18 * PA_PER_MMHG)
    cmap = plt.get_cmap("plasma")
    return {p: cmap(0.05 + 0.8 * (p - lo) / (hi - lo)) for p in iops_pa}


def plot_validation(results, path, title="", reference=True, abscissa="insertion"):
    """The validation grid: one panel per velocity, one curve per IOP, PQRST points marked, the
    paper's stated cutting forces (15 and 18 mmHg) and R at full width as reference marks.

    results: {(velocity m/s, iop Pa): Trace}; abscissa:
    'insertion' (mm) or 'time' (s). Returns {(velocity, iop): PQRST features}.
    """
    if not results:
        raise ValueError("plot_validation needs at least one (velocity, IOP) curve")
    if abscissa not in ("insertion", "time"):
        raise ValueError(f"abscissa must be 'insertion' or 'time', got {abscissa!r}")
    from corneal_cut_sim.paper import IOP_TOL_PA, load_paper_targets, stated_cutting_forces
    targets = load_paper_targets() if reference else None
    velocities = sorted({v for v, _ in results})
    iops = sorted({p for _, p in results})
    colours = iop_colours(iops)
    fig, axes = plt.subplots(1, len(velocities), figsize=(5.6 * len(velocities) + 0.8, 5.0),
                             sharey=True, layout="constrained", squeeze=False)
    feats_out = {}
    for ax, v in zip(axes[0], velocities):
        for p in iops:
            if (v, p) not in results:
                continue
            t, x, f = _curve(results[(v, p)], f"the curve at ({v} m/s, {p} Pa)")
            feats = extract_pqrst(t, x, f)
            feats_out[(v, p)] = feats
            absc = x * 1e3 if abscissa == "insertion" else t
            ax.plot(absc, f, color=colours[p], lw=1.6, label=f"{pa_to_mmhg(p):.0f} mmHg")
            for name, (tt, xx, ff) in pqrst_points(t, x, f, feats).items():
                ax.plot(xx * 1e3 if abscissa == "insertion" else tt, ff, POINT_MARKERS[name],
                        color=colours[p], mec="k", mew=0.6, ms=6)
        if targets is not None:
            for p, fr in stated_cutting_forces(v, targets):
                c = colours.get(min(colours, key=lambda q: abs(q - p))) if colours else "0.4"
                if min(abs(q - p) for q in iops) > IOP_TOL_PA:
                    c = "0.4"
                ax.axhline(fr, color=c, ls="--", lw=1.1)
                ax.annotate(f"paper {pa_to_mmhg(p):.0f} mmHg: {fr:.3f} N", (0.0, fr),
                            xycoords=("axes fraction", "data"), xytext=(4, 3),
                            textcoords="offset points", ha="left", fontsize=8, color="0.2",
                            bbox={"fc": "white", "ec": "none", "alpha": 0.75, "pad": 0.5})
            xr = targets["r_insertion_m"]
            if abscissa == "insertion":
                ax.axvline(xr * 1e3, color="tab:purple", ls=":", lw=1.2)
                ax.annotate(f"R: full width at {xr * 1e3:.1f} mm", (xr * 1e3, 0.02),
                            xycoords=("data", "axes fraction"), xytext=(3, 0),
                            textcoords="offset points", fontsize=8, color="tab:purple")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_title(f"{v * 1e3:g} mm/s")
        ax.set_xlabel(X_LABEL if abscissa == "insertion" else T_LABEL)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(F_LABEL)
    handles, labels = axes[0][0].get_legend_handles_labels()
    for ax in axes[0][1:]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    for name, m in POINT_MARKERS.items():
        handles.append(plt.Line2D([], [], ls="", marker=m, color="0.7", mec="k", mew=0.6))
        labels.append(f"{name}")
    if targets is not None:
        handles.append(plt.Line2D([], [], ls="--", color="0.4"))
        labels.append("paper: cutting force (Q-R)")
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 11), fontsize=8,
               frameon=False)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return feats_out


def _draw_frame(ax, v, tris, face_cols, cut, blade, centre, half, elev, azim):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    keep = np.ones(len(tris), bool)
    if centre is not None:  # a window: faces with every vertex inside it
        keep = np.all(np.abs(v[tris] - centre).max(axis=2) <= half, axis=1)
    ax.add_collection3d(Poly3DCollection(v[tris[keep]], facecolors=face_cols[keep],
                                         edgecolors=(0, 0, 0, 0.15), linewidths=0.2))
    pts = [v[np.unique(tris[keep])]] if keep.any() else [v]
    if cut is not None and len(cut):
        ax.add_collection3d(Poly3DCollection(v[cut], facecolors=(0.47, 0, 0, 1),
                                             edgecolors=(0, 0, 0, 0.3), linewidths=0.2))
    if blade is not None:
        bv, bt = blade
        alpha = 0.9 if centre is None else 0.3  # close up: see the cut through the blade
        ax.add_collection3d(Poly3DCollection(bv[bt], facecolors=(0.67, 0.67, 0.7, alpha),
                                             edgecolors=(0.2, 0.2, 0.2, 0.6), linewidths=0.3))
        pts.append(bv)
        if centre is not None:
            ax.set_clip_on(True)
    if centre is None:
        allp = np.vstack(pts)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        c, r = 0.5 * (lo + hi), 0.5 * (hi - lo).max()
    else:
        c, r = centre, half
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - 0.5 * r, c[2] + 0.5 * r)
    ax.set_box_aspect((1, 1, 0.5))
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")


def plot_surface_frame(vertices, triangles, von_mises_pa, path, cut_triangles=None, blade=None,
                       title="", elev=28.0, azim=-120.0, zoom_m=None):
    """A matplotlib 3-D render of one recording frame: the surface (vertices (nn, 3) m,
    triangles (nt, 3)) coloured by von Mises stress (nn,) Pa on the recording's fixed colour
    scale (face colour: mean of its vertices), the cut (triangles over the same vertices, dark
    red) and the blade ((verts (nb, 3) m, tris), grey). zoom_m: also a second panel, a window of
    this half-width (m) around the blade tip (the first blade vertex)."""
    v = np.asarray(vertices, dtype=float) * 1e3
    tris = np.asarray(triangles)
    cut = None if cut_triangles is None else np.asarray(cut_triangles)
    bl = None if blade is None else (np.asarray(blade[0], float) * 1e3, np.asarray(blade[1]))
    face_cols = colour_scale.stress_colours(
        np.asarray(von_mises_pa, dtype=float)[tris].mean(axis=1)) / 255.0
    panels = [(None, None, "whole cornea")]
    if zoom_m is not None and bl is not None:
        panels.append((bl[0][0], zoom_m * 1e3, f"around the blade tip (+/- {zoom_m * 1e3:g} mm)"))
    fig = plt.figure(figsize=(7.0 * len(panels) + 1.0, 6.0), layout="constrained")
    for k, (centre, half, sub) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1, projection="3d")
        _draw_frame(ax, v, tris, face_cols, cut, bl, centre, half, elev, azim)
        ax.set_title(sub, fontsize=10)
    sm = plt.cm.ScalarMappable(norm=LogNorm(colour_scale.VM_MIN_PA / 1e3, colour_scale.VM_MAX_PA / 1e3),
                               cmap=ListedColormap(colour_scale.LUT / 255.0))
    fig.colorbar(sm, ax=fig.axes, shrink=0.6, pad=0.02,
                 label="von Mises stress [kPa] (fixed log scale, as in the rerun recording)")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_session_frame(session, path, title="", **kw):
    """:func:`plot_surface_frame` of a session's current state (surface, cut, blade)."""
    sf = session.surface()
    plot_surface_frame(sf.vertices, sf.triangles, sf.von_mises_pa, path,
                       cut_triangles=session.cut_triangles(), blade=session.blade_triangles(),
                       title=title, **kw)
