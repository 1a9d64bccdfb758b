"""Settings of the dictionary fit (config section ``fit``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from stepedge.config.schema import Section

__all__ = [
    "GradientSettings",
    "GammaSettings",
    "AnisotropySettings",
    "FlatnessSettings",
    "IntervalSettings",
    "BlurSettings",
    "FitSettings",
]


@dataclass(frozen=True, kw_only=True)
class GradientSettings(Section):
    """The wavelet estimator of the gradient magnitudes in Eq. 2 (``fit.gradient``)."""

    SECTION: ClassVar[str] = "fit.gradient"
    wavelet: str
    level: int
    threshold_sigmas: float


@dataclass(frozen=True, kw_only=True)
class GammaSettings(Section):
    """The global scale gamma (``fit.gamma``, Eq. 1, 3)."""

    SECTION: ClassVar[str] = "fit.gamma"
    mode: str
    min: float
    max: float
    step: float
    value: float


@dataclass(frozen=True, kw_only=True)
class AnisotropySettings(Section):
    """The anisotropy the reported fits are constrained to (``fit.g``, Eq. 4)."""

    SECTION: ClassVar[str] = "fit.g"
    mode: str
    value: float | None


@dataclass(frozen=True, kw_only=True)
class FlatnessSettings(Section):
    """Detection of channels too flat to discriminate (``fit.flat``, Sect. 6)."""

    SECTION: ClassVar[str] = "fit.flat"
    noise_factor: float
    mu_factor: float
    coalbedo_factor: float
    axes: tuple[str, ...]


@dataclass(frozen=True, kw_only=True)
class IntervalSettings(Section):
    """The intervals of the fitted channels (``fit.interval``, :mod:`stepedge.fit.intervals`)."""

    SECTION: ClassVar[str] = "fit.interval"
    confidence: float
    poor_fit_p: float
    min_sigma: float


@dataclass(frozen=True, kw_only=True)
class BlurSettings(Section):
    """The camera's line spread, a global nuisance of the fit like gamma (``fit.blur``,
    :mod:`stepedge.fit.blur`)."""

    SECTION: ClassVar[str] = "fit.blur"
    mode: str
    sigma_mm: float
    max_mm: float
    step_mm: float
    candidates: int


@dataclass(frozen=True, kw_only=True)
class FitSettings(Section):
    """The dictionary fit (config section ``fit``, Sect. 4.2, 5.6, 6). ``lambda_`` is ``fit.lambda``."""

    SECTION: ClassVar[str] = "fit"
    lambda_: float = field(metadata={"key": "lambda"})
    n_runner_up: int
    gamma: GammaSettings
    g: AnisotropySettings
    flat: FlatnessSettings
    interval: IntervalSettings
    blur: BlurSettings
    gradient: GradientSettings
