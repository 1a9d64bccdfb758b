"""Figures: one function a figure, data in, figure out (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from stepedge.dictionary import Dictionary

__all__ = ["subset_indices", "figure_dictionary_subset", "figure_linearity", "figure_flat_field",
           "figure_gamma_curve", "figure_best_fit", "figure_distance_maps", "figure_render_back", "save_figure"]


def subset_indices(n: int, k: int) -> np.ndarray:
    """At most ``k`` indices spread evenly over ``range(n)``, ends included."""
    if n <= k:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(int))


def figure_dictionary_subset(d: "Dictionary", max_mu: int = 6, max_alpha: int = 6, channel: int = 1) -> "Figure":
    """Fig. 7 of the paper: records for a subset of (mu, alpha), one curve per g, per thickness.

    mu grows to the right, alpha downwards; the vertical line marks the step edge (x = 0).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    imu = subset_indices(len(d.mu_per_mm), max_mu)
    ia = subset_indices(len(d.alpha), max_alpha)
    n_t = len(d.t_mm)
    fig, axes = plt.subplots(len(ia), len(imu) * n_t, figsize=(1.6 * len(imu) * n_t + 1, 1.3 * len(ia) + 1),
                             sharex=True, sharey=True, squeeze=False)
    colours = plt.cm.viridis(np.linspace(0, 0.9, len(d.g)))
    for it, t in enumerate(d.t_mm):
        for col, j in enumerate(imu):
            for row, i in enumerate(ia):
                ax = axes[row, it * len(imu) + col]
                for ig, g in enumerate(d.g):
                    ax.plot(d.x_mm, d.records[it, ig, j, i, channel], color=colours[ig], lw=0.8,
                            label=f"g={g:g}")
                ax.axvline(0.0, color="tab:blue", lw=0.5)
                ax.set_ylim(0, 1.05)
                if row == 0:
                    ax.set_title(f"t={t:g} mm\nmu={d.mu_per_mm[j]:g}/mm", fontsize=7)
                if it * len(imu) + col == 0:
                    ax.set_ylabel(f"alpha={d.alpha[i]:g}", fontsize=7)
                ax.tick_params(labelsize=6)
    axes[0, 0].legend(fontsize=5, loc="upper left")
    fig.supxlabel("position across the edge [mm]", fontsize=8)
    fig.supylabel(f"reflectance factor ({d.channels[channel]})", fontsize=8)
    fig.tight_layout()
    return fig


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


CHANNEL_COLOURS = ("tab:red", "tab:green", "tab:blue")


def figure_linearity(calibration: dict) -> "Figure":
    """Camera linearity on the six neutral patches (Sect. 5.2): measured vs reference, and residuals."""
    plt = _pyplot()
    ref = np.asarray(calibration["neutral_patches"]["reference_rgb"], float)
    meas = np.asarray(calibration["neutral_patches"]["measured_rgb"], float)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(8, 3.2))
    for c, name in enumerate("RGB"):
        lin = calibration["linearity"][name]
        x = np.linspace(0, ref[:, c].max() * 1.05, 10)
        ax0.plot(ref[:, c], meas[:, c], "o", color=CHANNEL_COLOURS[c], ms=4)
        ax0.plot(x, lin["gain"] * x + lin["offset"], color=CHANNEL_COLOURS[c], lw=0.8,
                 label=f"{name}: gain {lin['gain']:.3f}, R2 {lin['r_squared']:.5f}")
        resid = (meas[:, c] - lin["offset"]) / lin["gain"] - ref[:, c]
        ax1.plot(ref[:, c], resid, "o-", color=CHANNEL_COLOURS[c], ms=4, lw=0.8,
                 label=f"{name}: worst {lin['worst_deviation']:.4f}")
    ax0.set(xlabel="reference reflectance", ylabel="measured (linear raw)", title="neutral patches")
    ax1.axhline(0, color="k", lw=0.5)
    ax1.set(xlabel="reference reflectance", ylabel="deviation from the linear fit", title="residuals")
    ax0.legend(fontsize=6)
    ax1.legend(fontsize=6)
    fig.tight_layout()
    return fig


def figure_flat_field(relative: np.ndarray, calibration: dict) -> "Figure":
    """Fig. 6: per-channel relative intensity, iso-lines every 1 % (image) and 0.1 % (measurement region)."""
    plt = _pyplot()
    ff = calibration["flat_field"]
    x0, y0, x1, y1 = ff["region_px"]
    fig, axes = plt.subplots(2, 3, figsize=(10, 6))
    for c, name in enumerate("RGB"):
        img = relative[..., c]
        ax = axes[0, c]
        im = ax.imshow(img, cmap="viridis")
        ax.contour(img, levels=ff["iso_levels_image"], colors="w", linewidths=0.4)
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="r", lw=0.8))
        ax.set_title(f"{name}: relative intensity, 1 % iso-lines", fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046)
        crop = img[y0:y1, x0:x1]
        ax = axes[1, c]
        im = ax.imshow(crop, cmap="viridis")
        ax.contour(crop, levels=ff["iso_levels_region"], colors="w", linewidths=0.4)
        dev = ff["mean_abs_deviation_rgb"][c]
        ax.set_title(f"measurement region, 0.1 % iso-lines\nmean |deviation| {100 * dev:.3f} %", fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    return fig


def figure_gamma_curve(result) -> "Figure":
    """Fig. 8: the aggregate error of Eq. 3 against gamma, and the g curve of Eq. 4."""
    plt = _pyplot()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(8, 3))
    ax0.plot(result.gamma_grid, result.gamma_objective, lw=1)
    ax0.axvline(result.gamma, color="tab:red", lw=0.8, ls="--", label=f"gamma = {result.gamma:.3f}")
    ax0.set(xlabel="gamma", ylabel="aggregate error (Eq. 3)", title="global scale gamma")
    ax0.legend(fontsize=7)
    ax1.plot(result.g_grid, result.g_objective, "o-", ms=3, lw=1)
    ax1.axvline(result.g_selected, color="tab:red", lw=0.8, ls="--", label=f"g = {result.g_selected:g}")
    ax1.set(xlabel="g", ylabel="global error (Eq. 4)", title="anisotropy g")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _record_index(prepared, mu: float, alpha: float, g: float) -> int:
    ig = int(np.argmin(np.abs(prepared.g - g)))
    im = int(np.argmin(np.abs(prepared.mu_per_mm - mu)))
    ia = int(np.argmin(np.abs(prepared.alpha - alpha)))
    return int(np.ravel_multi_index((ig, im, ia), prepared.grid_shape))


def figure_best_fit(prepared, measurement, result, gamma: float, fit_config) -> "Figure":
    """Fig. 9: per channel and thickness the scaled measured profile, the best-fit record, its grid
    neighbours in mu and alpha, and the wavelet-estimated gradient magnitudes of measurement and fit."""
    from stepedge.fit import wavelet_gradient_magnitude

    plt = _pyplot()
    n_t = len(measurement.thickness_mm)
    fig, axes = plt.subplots(2 * n_t, 3, figsize=(11, 2.4 * 2 * n_t), sharex=True, squeeze=False)
    x = measurement.x_mm
    kw = prepared.gradient_kwargs()
    for c, fit in enumerate(result.constrained):
        best = _record_index(prepared, fit.mu_per_mm, fit.alpha, fit.g)
        ig, im, ia = np.unravel_index(best, prepared.grid_shape)
        neighbours = []
        for dm, da in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            jm, ja = im + dm, ia + da
            if 0 <= jm < prepared.mu_per_mm.size and 0 <= ja < prepared.alpha.size:
                neighbours.append(int(np.ravel_multi_index((ig, jm, ja), prepared.grid_shape)))
        for k, t in enumerate(measurement.thickness_mm):
            it = int(np.argmin(np.abs(prepared.t_mm - t)))
            meas = gamma * measurement.profiles[k, c]
            ax, axg = axes[2 * k, c], axes[2 * k + 1, c]
            for j in neighbours:
                ax.plot(x, prepared.profiles[it, c, j], color="0.7", lw=0.6)
                axg.plot(x, prepared.gradients[it, c, j], color="0.7", lw=0.6)
            ax.plot(x, meas, color="k", lw=0.9, label="measured x gamma")
            ax.plot(x, prepared.profiles[it, c, best], color=CHANNEL_COLOURS[c], lw=1.2, label="best fit")
            axg.plot(x, wavelet_gradient_magnitude(meas[None], prepared.gradient_spacing, **kw)[0], color="k", lw=0.9)
            axg.plot(x, prepared.gradients[it, c, best], color=CHANNEL_COLOURS[c], lw=1.2)
            flag = " (flagged)" if fit.flagged else ""
            ax.set_title(f"{fit.channel}, t={t:g} mm: mu={fit.mu_per_mm:g}/mm, alpha={fit.alpha:g}, "
                         f"g={fit.g:g}{flag}", fontsize=7)
            ax.set_ylabel("reflectance factor", fontsize=7)
            axg.set_ylabel("|gradient| [per pixel]", fontsize=7)
            for a in (ax, axg):
                a.tick_params(labelsize=6)
    axes[0, 0].legend(fontsize=6)
    for a in axes[-1]:
        a.set_xlabel("position across the edge [mm]", fontsize=7)
    fig.suptitle(f"{measurement.material}: best fits (grey: neighbouring records)", fontsize=9)
    fig.tight_layout()
    return fig


def figure_distance_maps(maps, material: str) -> "Figure":
    """Fig. 10: the Eq. 1 distance over (1 - alpha, mu) for each g and channel; solid green cross: best
    overall fit, dashed green: best per g, dashed red: similar media of the best fit (Eqs. 5-7)."""
    from stepedge.similarity import similar_parameters

    plt = _pyplot()
    n_g = maps[0].g.size
    fig, axes = plt.subplots(len(maps), n_g, figsize=(1.9 * n_g + 1, 1.9 * len(maps) + 0.8), squeeze=False)
    for c, m in enumerate(maps):
        coalbedo = 1.0 - m.alpha
        order = np.argsort(coalbedo)
        ib = m.best_g_index
        pred = similar_parameters(m.min_mu_per_mm[ib], m.min_alpha[ib], float(m.g[ib]), m.g)
        for ig in range(n_g):
            ax = axes[c, ig]
            z = np.log10(m.distance[ig][:, order] + 1e-12)
            ax.pcolormesh(coalbedo[order], m.mu_per_mm, z, shading="nearest", cmap="magma_r")
            ax.set_xscale("log")
            style = "-" if ig == ib else "--"
            ax.axvline(1 - m.min_alpha[ig], color="lime", lw=0.8, ls=style)
            ax.axhline(m.min_mu_per_mm[ig], color="lime", lw=0.8, ls=style)
            if ig != ib:
                ax.axvline(1 - pred.alpha[ig], color="red", lw=0.8, ls="--")
                ax.axhline(pred.mu_per_mm[ig], color="red", lw=0.8, ls="--")
            ax.set_title(f"{'RGB'[c] if len(maps) == 3 else c}, g={m.g[ig]:g}", fontsize=7)
            ax.tick_params(labelsize=5)
    fig.supxlabel("co-albedo 1 - alpha", fontsize=8)
    fig.supylabel("mu [1/mm]", fontsize=8)
    fig.suptitle(f"{material}: distance maps (log10) and similarity theory", fontsize=9)
    fig.tight_layout()
    return fig


def figure_render_back(measurement, rendered: np.ndarray, gamma: float, fits) -> "Figure":
    """Thin-material validation (Fig. 4 idea): measured and re-rendered edges side by side as images
    (profile repeated along the edge), and the profiles overlaid per channel and thickness."""
    plt = _pyplot()
    n_t = len(measurement.thickness_mm)
    fig, axes = plt.subplots(n_t, 2, figsize=(10, 2.8 * n_t), squeeze=False,
                             gridspec_kw={"width_ratios": [1, 1.6]})
    x = measurement.x_mm
    for k, t in enumerate(measurement.thickness_mm):
        meas = np.clip(gamma * measurement.profiles[k].T, 0, 1)  # (pixels, 3)
        virt = np.clip(rendered[k].T, 0, 1)
        strip = np.concatenate([np.repeat(meas[None], 60, axis=0), np.ones((4, x.size, 3)),
                                np.repeat(virt[None], 60, axis=0)], axis=0) ** (1 / 2.2)
        ax = axes[k, 0]
        ax.imshow(strip, aspect="auto", extent=(x[0], x[-1], 124, 0))
        ax.set_yticks([30, 94], ["measured x gamma", "virtual"], fontsize=7)
        ax.set_title(f"t = {t:g} mm (display gamma 2.2)", fontsize=8)
        ax = axes[k, 1]
        for c, fit in enumerate(fits):
            ax.plot(x, gamma * measurement.profiles[k, c], color=CHANNEL_COLOURS[c], lw=0.8, alpha=0.6)
            ax.plot(x, rendered[k, c], color=CHANNEL_COLOURS[c], lw=1.2, ls="--",
                    label=f"{fit.channel}: mu={fit.mu_per_mm:g}, alpha={fit.alpha:g}")
        ax.set(xlabel="position across the edge [mm]", ylabel="reflectance factor")
        ax.legend(fontsize=6)
    fig.suptitle(f"{measurement.material}: measured (solid) and rendered back (dashed)", fontsize=9)
    fig.tight_layout()
    return fig


def save_figure(fig: "Figure", path: str | Path, dpi: int = 120) -> None:
    """Write a figure atomically (temporary name, then rename)."""
    import matplotlib.pyplot as plt

    from stepedge.io import atomic_output

    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
