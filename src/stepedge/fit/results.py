"""What a fit gives: a channel's fit (:class:`ChannelFit`), the global fit of gamma, g and the blur over
every material (:class:`GlobalFit`, ``measurement.json``), a material's fit at it (:class:`MaterialFit`,
``fit.json``), and the whole measurement Table 1 is built from (:class:`MeasurementResult`).

:mod:`stepedge.fit.measurement` computes them; :mod:`stepedge.formats.results_json` writes and reads them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from stepedge.fit.flatness import FlatnessReport
from stepedge.fit.slices import Uncertainty
from stepedge.medium import Medium

__all__ = [
    "RecordMatch",
    "ChannelFit",
    "GlobalFit",
    "GlobalFitValues",
    "MaterialFit",
    "MeasurementResult",
    "measurement_result",
    "GConstraint",
    "g_constraint",
    "STATUS_REASONS",
]


#: Every reason a channel's status may give, in the order they are listed.
STATUS_REASONS = (
    "flat_mu",
    "flat_coalbedo",
    "interval_at_grid_edge",
    "gamma_at_bound",
    "poor_fit",
    "captures_disagree",
)


@dataclass(frozen=True)
class RecordMatch:
    """One dictionary record and its Eq. 1 objective."""

    medium: Medium
    distance: float


@dataclass(frozen=True)
class ChannelFit:
    """Result of Eq. 1 for one material and channel, with its uncertainty and status."""

    material: str
    channel: str
    medium: Medium
    fit_error: float
    runner_up: tuple[RecordMatch, ...]
    flatness: FlatnessReport
    uncertainty: Uncertainty
    status: tuple[str, ...] = field(default=("ok",))

    @property
    def flagged(self) -> bool:
        """Not to be trusted as it stands: any status but ``ok``."""
        return self.status != ("ok",)


@dataclass(frozen=True)
class GlobalFit:
    """The global part of the measurement (``results/fit/measurement.json``): gamma (Eq. 3), g (Eq. 4)
    and the camera's line spread, over every material and channel.

    ``g_selected`` is Eq. 4's choice (or the fixed value), ``g_objective_by_material`` Eq. 4's curve
    within each material; ``g_lo``/``g_hi`` the global range of consistent g and ``g_best`` its
    sub-grid best (``select``; ``fixed``: the g itself, or the range it was given; NaN otherwise),
    ``gamma_at_bound`` whether gamma sits on an end of its search range; ``blur_*`` the camera's line
    spread the records were blurred with (:mod:`stepedge.fit.blur`: its mode, sd, and the search's sds and
    summed statistic, or the measured sd's standard error).
    """

    gamma: float
    gamma_grid: tuple[float, ...]
    gamma_objective: tuple[float, ...]
    g_grid: tuple[float, ...]
    g_objective: tuple[float, ...]
    g_selected: float
    lambda_: float
    g_mode: str = "select"
    g_objective_by_material: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    g_lo: float = float("nan")
    g_hi: float = float("nan")
    g_best: float = float("nan")
    gamma_at_bound: bool = False
    confidence: float = 0.95
    blur_mode: str = "none"
    blur_sigma_mm: float = 0.0
    blur_grid_mm: tuple[float, ...] = ()
    blur_objective: tuple[float, ...] = ()
    gamma_sd: float = float("nan")
    blur_sigma_mm_stderr: float | None = None


@dataclass(frozen=True)
class GlobalFitValues:
    """The global fit a material's fit was made at, by its values alone (not their curves): gamma (Eq. 3),
    the selected g (Eq. 4) and the sd of the camera's line spread the records were blurred with."""

    gamma: float
    g_selected: float
    blur_sigma_mm: float

    @classmethod
    def of(cls, glob: GlobalFit) -> GlobalFitValues:
        """The values of a global fit."""
        return cls(gamma=glob.gamma, g_selected=glob.g_selected, blur_sigma_mm=glob.blur_sigma_mm)


@dataclass(frozen=True)
class MaterialFit:
    """One material's fit (``fit.json``): its channel fits (Eq. 1), ``constrained`` at the selected g and
    ``free``, and the global fit they were made at (``at``)."""

    material: str
    at: GlobalFitValues
    constrained: tuple[ChannelFit, ...]
    free: tuple[ChannelFit, ...]


@dataclass(frozen=True)
class MeasurementResult:
    """The whole measurement: the global fit's gamma (Eq. 3) and g (Eq. 4), every field of
    :class:`GlobalFit`, and the fits (Eq. 1) of all materials (Table 1) or, in memory, of those
    :func:`fit_measurements` fitted: :func:`measurement_result` joins them.

    ``constrained`` holds the fits at the selected g (``g_selected`` for ``select``/``fixed``, each
    material's own for ``per_material``); ``free`` the unconstrained ones (with ``fit.g.mode: free``
    both hold the unconstrained fits; ``g_selected`` is still Eq. 4's choice). ``g_objective_by_material``
    is Eq. 4's curve within each material; ``g_lo``/``g_hi`` the global range of consistent g and
    ``g_best`` its sub-grid best (``select``; ``fixed``: the g itself, or the range it was given),
    ``gamma_at_bound`` whether gamma sits on an end of its search range; ``blur_*`` the camera's line
    spread the records were blurred with (:mod:`stepedge.fit.blur`: its mode, sd, and the search's sds and
    summed statistic, or the measured sd's standard error).
    """

    gamma: float
    gamma_grid: tuple[float, ...]
    gamma_objective: tuple[float, ...]
    g_grid: tuple[float, ...]
    g_objective: tuple[float, ...]
    g_selected: float
    lambda_: float
    constrained: tuple[ChannelFit, ...]
    free: tuple[ChannelFit, ...]
    g_mode: str = "select"
    g_objective_by_material: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    g_lo: float = float("nan")
    g_hi: float = float("nan")
    g_best: float = float("nan")
    gamma_at_bound: bool = False
    confidence: float = 0.95
    blur_mode: str = "none"
    blur_sigma_mm: float = 0.0
    blur_grid_mm: tuple[float, ...] = ()
    blur_objective: tuple[float, ...] = ()
    gamma_sd: float = float("nan")
    blur_sigma_mm_stderr: float | None = None


def measurement_result(
    glob: GlobalFit, constrained: Sequence[ChannelFit], free: Sequence[ChannelFit]
) -> MeasurementResult:
    """The global fit with the channel fits of one or several materials."""
    return MeasurementResult(
        constrained=tuple(constrained),
        free=tuple(free),
        **{f.name: getattr(glob, f.name) for f in dataclasses.fields(GlobalFit)},
    )


@dataclass(frozen=True)
class GConstraint:
    """The anisotropy the constrained fits share: Eq. 4's choice (``mode`` ``select``) or the user's
    (``fixed``), ``value``, and its selection interval [``lo``, ``hi``], the g consistent with every
    material and channel (``fixed`` without a global fit: the value itself)."""

    mode: str
    value: float
    lo: float
    hi: float


def g_constraint(result: GlobalFit | MeasurementResult, which: str = "constrained") -> GConstraint | None:
    """The g the ``which`` fits were constrained to, once for all channels; None for the free fits and
    with ``fit.g.mode`` ``free`` or ``per_material`` (each material's own g: its channels report it)."""
    if which != "constrained" or result.g_mode not in ("select", "fixed"):
        return None
    return GConstraint(mode=result.g_mode, value=float(result.g_selected), lo=float(result.g_lo), hi=float(result.g_hi))
