"""Matplotlib figures of force curves (PNG). Only the figure code lives here."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from corneal_cut_sim.analysis.features import extract_pqrst  # noqa: E402


def plot_run(rows, path, title="", reference=None):
    """Force against insertion and against time, PQRST points marked.

    rows: (n, 12) as in the simulate CSV; reference: optional dict of paper values
    {'plateau_n': float, 'full_width_at_m': float} drawn as reference marks.
    """
    t, x, f = rows[:, 0], rows[:, 1], rows[:, 8]
    feats = extract_pqrst(t, x, f)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    for ax, absc, label, scale in ((axes[0], x, "tip insertion from first contact [mm]", 1e3),
                                   (axes[1], t, "time [s]", 1.0)):
        ax.plot(absc * scale, f, color="tab:blue", lw=1.5, label="simulated axial force")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel("axial force on the keratome [N]")
        ax.grid(alpha=0.3)
    if feats.has_pqrst or np.isfinite(feats.peak_force_n):
        pts = {"P": (feats.peak_time_s, feats.peak_force_n), "Q": (feats.q_time_s, feats.q_force_n),
               "R": (feats.r_time_s, feats.plateau_force_n)}
        for name, (tt, ff) in pts.items():
            if np.isfinite(tt):
                xx = np.interp(tt, t, x)
                axes[0].plot(xx * 1e3, ff, "o", color="tab:red")
                axes[0].annotate(name, (xx * 1e3, ff), textcoords="offset points", xytext=(4, 6))
                axes[1].plot(tt, ff, "o", color="tab:red")
                axes[1].annotate(name, (tt, ff), textcoords="offset points", xytext=(4, 6))
    if reference:
        if "plateau_n" in reference:
            for ax in axes:
                ax.axhline(reference["plateau_n"], color="tab:green", ls="--", lw=1.2,
                           label=f"paper cutting force {reference['plateau_n']:.3f} N")
        if "full_width_at_m" in reference:
            axes[0].axvline(reference["full_width_at_m"] * 1e3, color="tab:purple", ls=":",
                            label="paper: full width (R) at 1.6 mm")
    axes[0].legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return feats
