"""Each material's ``rendered_back.csv``: the fitted parameters rendered back in the virtual setup
(per thickness and pixel: the rendered profile, blurred by the camera's line spread the fit used, and
its stderr per channel, and the measured profile times gamma), and ``rendered_back_agreement.csv``:
per channel, how well the rendering explains the measurement, ``chi2`` of the differences over their
variance (the measurement's sd times gamma and the rendering's stderr in quadrature) summed over
thicknesses and pixels, its degrees of freedom ``dof`` (the pixels less the channel's two fitted
parameters, mu and alpha) and ``chi2_per_dof``, about 1 where the fit explains the data within noise."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from stepedge.capture.profiles import Profiles

__all__ = [
    "rendered_back_frame",
    "write_rendered_back_csv",
    "read_rendered_back_csv",
    "agreement_frame",
    "write_agreement_csv",
]


def rendered_back_frame(measurement: Profiles, rendered: np.ndarray, stderr: np.ndarray, gamma: float) -> pd.DataFrame:
    """One row per thickness and pixel; ``rendered``/``stderr`` are (thickness, channel, pixel)."""
    rows = []
    for k, t in enumerate(measurement.thickness_mm):
        for i, x in enumerate(measurement.x_mm):
            rows.append(
                {
                    "thickness_mm": t,
                    "x_mm": x,
                    **{ch: rendered[k, c, i] for c, ch in enumerate(measurement.bands)},
                    **{f"{ch}_stderr": stderr[k, c, i] for c, ch in enumerate(measurement.bands)},
                    **{
                        f"{ch}_measured_x_gamma": gamma * measurement.values[k, c, i]
                        for c, ch in enumerate(measurement.bands)
                    },
                }
            )
    return pd.DataFrame(rows)


def write_rendered_back_csv(
    path: str | Path, measurement: Profiles, rendered: np.ndarray, stderr: np.ndarray, gamma: float
) -> None:
    rendered_back_frame(measurement, rendered, stderr, gamma).to_csv(path, index=False, float_format="%.7g")


def read_rendered_back_csv(path: str | Path) -> pd.DataFrame:
    return pd.read_csv(path)


def agreement_frame(
    measurement: Profiles, rendered: np.ndarray, stderr: np.ndarray, gamma: float, blur_sigma_mm: float
) -> pd.DataFrame:
    """One row per channel: ``material, channel, chi2, dof, chi2_per_dof, blur_sigma_mm`` (module
    docstring); ``rendered``/``stderr`` are (thickness, channel, pixel), the measurement's own sd its
    ``stderr`` (a profile without one is refused)."""
    if measurement.stderr is None:
        raise ValueError(f"material {measurement.material!r}: the agreement needs the profiles' sd")
    var = (gamma * np.asarray(measurement.stderr)) ** 2 + np.asarray(stderr) ** 2
    resid2 = (gamma * np.asarray(measurement.values) - np.asarray(rendered)) ** 2
    chi2 = (resid2 / np.where(var > 0, var, np.inf)).sum(axis=(0, 2))
    dof = measurement.values.shape[0] * measurement.values.shape[2] - 2
    return pd.DataFrame(
        {
            "material": measurement.material,
            "channel": list(measurement.bands),
            "chi2": chi2,
            "dof": dof,
            "chi2_per_dof": chi2 / dof,
            "blur_sigma_mm": blur_sigma_mm,
        }
    )


def write_agreement_csv(path: str | Path, frame: pd.DataFrame) -> None:
    frame.to_csv(path, index=False, float_format="%.9g")
