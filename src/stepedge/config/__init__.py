"""The validated configuration as typed, frozen records; the schema is the only source of defaults.

The schema (``config.schema.yaml``, also reachable as ``workflow/schemas/config.schema.yaml``) is the
single definition of every key, its default and its description. :func:`load_config` validates a
mapping against it, fills the defaults, adds the checks a schema cannot express (strictly increasing
grids, a ring whose polar angles are ordered, files that exist) and returns a :class:`Config` whose
records (setup, grid, rendering, and the settings of every stage) are built from the filled-in
mapping, never from defaults of their own. Every problem is reported with the dotted key that holds
it. A stage's settings can also be built alone from a partial section, with the schema's defaults for
the rest: ``FitSettings.from_section({"lambda": 10})``.

Modules by subject: :mod:`~stepedge.config.errors` (:class:`ConfigError`),
:mod:`~stepedge.config.deprecated` (renamed keys), :mod:`~stepedge.config.yaml_files` (strict YAML
reading), :mod:`~stepedge.config.schema` (the schema, its defaults, validation, records built from a
section), :mod:`~stepedge.config.bands`, :mod:`~stepedge.config.setup`, :mod:`~stepedge.config.grid`
(grid, rendering, export), :mod:`~stepedge.config.capture` (calibration, profiles),
:mod:`~stepedge.config.fit`, :mod:`~stepedge.config.studies` (robustness, planning) and
:mod:`~stepedge.config.loading` (a whole configuration, :func:`load_config`). Import the public names
from ``stepedge.config``.
"""

from __future__ import annotations

from stepedge.config.bands import DEFAULT_BANDS, Band, band_names
from stepedge.config.capture import CalibrationSettings, CaptureAgreementSettings, ProfileSettings
from stepedge.config.errors import ConfigDeprecationWarning, ConfigError
from stepedge.config.fit import (
    AnisotropySettings,
    BlurSettings,
    FitSettings,
    FlatnessSettings,
    GammaSettings,
    GradientSettings,
    IntervalSettings,
)
from stepedge.config.grid import ExportSettings, Grid, RenderSettings, geometric_space, logit_space
from stepedge.config.loading import Config, check_band_usage, load_config, read_config_file, uses_calibration
from stepedge.config.schema import load_schema, section_defaults
from stepedge.config.setup import (
    RING_RESOLUTION_DEG,
    Gel,
    GlassSlip,
    Illumination,
    RecordGeometry,
    Reflector,
    ReflectorAlbedos,
    SampleSurface,
    Setup,
    SetupUncertainty,
)
from stepedge.config.studies import (
    ROBUSTNESS_LAYOUTS,
    ExpectedRange,
    PlanningNoise,
    PlanningRegion,
    PlanningSettings,
    RobustnessSettings,
    RobustnessTarget,
)
from stepedge.config.yaml_files import UniqueKeyLoader, check_config_file, load_yaml_file, load_yaml_text

__all__ = [
    "ConfigError",
    "ConfigDeprecationWarning",
    "Band",
    "DEFAULT_BANDS",
    "band_names",
    "check_band_usage",
    "uses_calibration",
    "GlassSlip",
    "Gel",
    "SampleSurface",
    "Reflector",
    "ReflectorAlbedos",
    "Illumination",
    "RecordGeometry",
    "Setup",
    "SetupUncertainty",
    "Grid",
    "RenderSettings",
    "CalibrationSettings",
    "CaptureAgreementSettings",
    "ProfileSettings",
    "GradientSettings",
    "GammaSettings",
    "AnisotropySettings",
    "FlatnessSettings",
    "IntervalSettings",
    "BlurSettings",
    "FitSettings",
    "ExportSettings",
    "RobustnessTarget",
    "RobustnessSettings",
    "ROBUSTNESS_LAYOUTS",
    "ExpectedRange",
    "PlanningNoise",
    "PlanningRegion",
    "PlanningSettings",
    "Config",
    "load_schema",
    "section_defaults",
    "load_config",
    "read_config_file",
    "load_yaml_file",
    "load_yaml_text",
    "check_config_file",
    "UniqueKeyLoader",
    "logit_space",
    "geometric_space",
    "RING_RESOLUTION_DEG",
]
