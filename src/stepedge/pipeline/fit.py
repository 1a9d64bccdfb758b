"""Rules fit_global, fit_material and tables (paper Sect. 4.2, 5.6, 6): gamma and g over every
material, each material at them with its Fig. 9, Fig. 10 and similarity check, and Table 1."""

from __future__ import annotations

import contextlib
import dataclasses
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from stepedge.capture.line_spread import profile_line_spread_mm
from stepedge.capture.profiles import Profiles
from stepedge.config import Config, load_config
from stepedge.fit.blur import blur_records, choose_blur, line_spread_of
from stepedge.fit.measurement import (
    GlobalFitValues,
    MaterialFit,
    at_global_gamma_and_g,
    fit_global,
    fit_measurements,
    measurement_result,
)
from stepedge.fit.search import (
    PreparedDictionary,
    objective_at_gamma,
    prepare_dictionary,
    quadratic_coefficients,
)
from stepedge.fit.similarity import distance_maps
from stepedge.formats.calibration_json import line_spread_sigma_mm, read_calibration_json
from stepedge.formats.chart_fit import read_chart_fit_json
from stepedge.formats.media import write_mitsuba_json, write_mitsuba_spectral_xml, write_mitsuba_xml
from stepedge.formats.pbrt_media import write_pbrt_media
from stepedge.formats.profiles_csv import read_profiles_csv
from stepedge.formats.reflector_response import read_reflector_response
from stepedge.formats.results_json import (
    read_global_fit_json,
    read_material_fit_json,
    write_global_fit_json,
    write_material_fit_json,
    write_results_json,
)
from stepedge.formats.similarity_json import similarity_document, write_similarity_json
from stepedge.formats.store import Dictionary, open_dictionary, verify_store
from stepedge.formats.tables import write_results_csv, write_results_markdown, write_runner_up_csv
from stepedge.io import atomic_output
from stepedge.pipeline.common import effective_config
from stepedge.pipeline.stage import Rule
from stepedge.plots.common import save_figure
from stepedge.plots.fit import figure_best_fit, figure_distance_maps, figure_gamma_curve
from stepedge.provenance import Provenance, config_digest, input_files, workflow_command
from stepedge.render.bare_print import in_air_response
from stepedge.render.dictionary import setup_digest, software_versions

__all__ = [
    "checked_dictionary",
    "prepare",
    "read_measurements",
    "fit_global_stage",
    "fit_material_stage",
    "result_provenance",
    "tables_stage",
]

log = logging.getLogger(__name__)

#: The tables rule's inputs that are not a measurement's input files (its provenance).
_TABLES_OWN_INPUTS = ("measurement", "fits", "store", "chart_fit")


def checked_dictionary(
    config_data: Mapping[str, Any],
    store: str | Path,
    calibration_json: str | Path | None,
    reflector_response_json: str | Path | None = None,
) -> tuple[Config, Dictionary]:
    """Open the dictionary, refusing one whose setup digest differs from this config and calibration
    (and the reflector's base albedos solved through ``reflector_response_json``)."""
    config = effective_config(config_data, calibration_json, reflector_response_json)
    return config, open_dictionary(store, expected_digest=setup_digest(config))


def setup_sd(
    config: Config, calibration_json: str | Path | None, reflector_response_json: str | Path | None = None
) -> dict[str, tuple[float, ...]]:
    """The sd of each setup parameter of the budget but the sample thickness (config
    ``setup.uncertainty``), per band: the reflector albedos' as given, else the calibration's standard
    error of the albedo it measured (``albedo_source: calibration``), else 0. The records' derivatives
    are with respect to the base albedo they render: a glossy print's measured albedo's sd becomes its
    base's through the chain rule, divided by the bare print's slope dR/d(rho) at the base
    (:meth:`stepedge.render.bare_print.InAirResponse.slope`, the response of ``reflector_response_json``,
    rendered when not given)."""
    unc = config.setup.uncertainty
    n = len(config.bands)
    stderr: dict[str, tuple[float, ...] | None] = {"white": None, "black": None}
    if config.albedo_source == "calibration" and calibration_json is not None:
        refl = read_calibration_json(calibration_json)["reflector"]
        for colour in stderr:
            values = refl.get(f"{colour}_albedo_stderr")
            stderr[colour] = None if values is None else tuple(float(v) for v in values)
    out = {f"reflector_{c}": unc.albedo_sd(c, n, stderr[c]) for c in ("white", "black")}
    albedos = config.reflector_albedos
    if albedos.meaning == "measured" and config.setup.reflector.glossy and albedos.solved:
        response = (
            in_air_response(config.setup, config.render)
            if reflector_response_json is None
            else read_reflector_response(reflector_response_json)
        )
        for colour, base in (("white", albedos.white_base), ("black", albedos.black_base)):
            sd = out[f"reflector_{colour}"]
            out[f"reflector_{colour}"] = tuple(s / response.slope(b) if s > 0 else 0.0 for s, b in zip(sd, base))
    for name, sd in unc.geometric_sd().items():
        if name != "thickness":
            out[name] = (float(sd),) * n
    return out


def prepare(
    config: Config,
    d: Dictionary,
    blur_sigma_mm: float = 0.0,
    calibration_json: str | Path | None = None,
    reflector_response_json: str | Path | None = None,
) -> PreparedDictionary:
    """The dictionary prepared for the fit with the config's gradient estimator, its records (and their
    setup derivatives) blurred by the camera's line spread (:func:`stepedge.fit.blur.blur_records`), with
    the setup's uncertainty budget (:func:`setup_sd`, ``setup.uncertainty.thickness_mm``)."""
    records = blur_records(d.records, blur_sigma_mm, float(d.x_mm[1] - d.x_mm[0]))
    return prepare_dictionary(
        records,
        t_mm=d.t_mm,
        g=d.g,
        mu_per_mm=d.mu_per_mm,
        alpha=d.alpha,
        channel=d.channels,
        x_mm=d.x_mm,
        stderr=d.stderr,
        error_cov=d.error_cov,
        error_sharing="path_set" if d.attrs.get("integrator") == "fast" else "record",
        gradient=config.fit.gradient,
        derivatives=d.derivatives,
        derivative_parameters=d.derivative_parameters,
        setup_sd=setup_sd(config, calibration_json, reflector_response_json),
        thickness_sd_mm=config.setup.uncertainty.thickness_mm,
        derivative_blur_mm=blur_sigma_mm,
        unblurred=d.records if blur_sigma_mm > 0 else None,
    )


def read_measurements(materials: Sequence[str], profile_csvs: Sequence[str | Path]) -> list[Profiles]:
    if len(materials) != len(profile_csvs):
        raise ValueError(f"{len(materials)} materials but {len(profile_csvs)} profile files")
    return [read_profiles_csv(p, m) for m, p in zip(materials, profile_csvs)]


def fit_global_stage(rule: Rule) -> None:
    """The global part of the measurement: gamma by Eq. 3 and g by Eq. 4 over all materials and channels.

    ``rule``: input ``store``, ``calibration`` (optional), ``line_spread`` (optional: the calibration
    whose measured line spread blurs the records, ``fit.blur.mode: measured`` with raw input),
    ``profiles`` (one per material); output ``measurement``, ``gamma`` (Fig. 8); params ``config``,
    ``materials``."""
    config, d = checked_dictionary(
        rule.params["config"], rule.input["store"], rule.path("calibration"), rule.path("reflector")
    )
    measurements = read_measurements(rule.params["materials"], rule.paths("profiles"))
    prepared = prepare(config, d, 0.0, rule.path("calibration"), rule.path("reflector"))
    line_spread = rule.path("line_spread")
    measured = None
    if line_spread:  # the camera's, with the profile stage's resampling and binning (stepedge.capture.line_spread)
        camera_mm, camera_se, pitch_um = line_spread_sigma_mm(read_calibration_json(line_spread), str(line_spread))
        measured = profile_line_spread_mm(
            camera_mm, camera_se, pitch_um, config.profile.interpolation_order, config.setup.record
        )
    blur = choose_blur(prepared, measurements, config.fit, measured)
    if blur.sigma_mm > 0:
        prepared = prepare(config, d, blur.sigma_mm, rule.path("calibration"), rule.path("reflector"))
        log.info(
            "the records are blurred by the camera's line spread, sd %g mm (fit.blur.mode: %s)",
            blur.sigma_mm,
            blur.mode,
        )
    result = dataclasses.replace(
        fit_global(prepared, measurements, config.fit),
        blur_mode=blur.mode,
        blur_sigma_mm=blur.sigma_mm,
        blur_grid_mm=blur.grid_mm,
        blur_objective=blur.objective,
        blur_sigma_mm_stderr=blur.sigma_mm_stderr,
    )
    if blur.mode == "search" and len(blur.grid_mm) > 1 and blur.sigma_mm >= blur.grid_mm[-1]:
        log.warning(
            "the camera's line spread, sd %g mm, is on the end of its search range (fit.blur.max_mm): "
            "widen it, or check the focus",
            blur.sigma_mm,
        )
    if result.gamma_at_bound:
        log.warning(
            "gamma = %g is on an end of its search range [%g, %g] (fit.gamma): widen the range or check "
            "the calibration; every channel's status says gamma_at_bound",
            result.gamma,
            config.fit.gamma.min,
            config.fit.gamma.max,
        )
    with atomic_output(rule.output["measurement"]) as tmp:
        write_global_fit_json(result, tmp)
        save_figure(figure_gamma_curve(result), rule.output["gamma"])


def fit_material_stage(rule: Rule) -> None:
    """One material at the global gamma and g (Eq. 1), with its Fig. 9 and Fig. 10 and similarity check.

    ``rule``: input ``store``, ``calibration`` (optional), ``profiles``, ``measurement`` (the global fit);
    output ``fit``, ``similarity``, ``fig9``, ``fig10``; params ``config``; wildcard ``material``."""
    material = rule.wildcards["material"]
    config, d = checked_dictionary(
        rule.params["config"], rule.input["store"], rule.path("calibration"), rule.path("reflector")
    )
    glob = read_global_fit_json(rule.input["measurement"])
    prepared = prepare(config, d, glob.blur_sigma_mm, rule.path("calibration"), rule.path("reflector"))
    (meas,) = read_measurements([material], [rule.input["profiles"]])
    extra = {(material, ch): ("gamma_at_bound",) for ch in meas.bands} if glob.gamma_at_bound else None
    res = fit_measurements(
        prepared,
        [meas],
        at_global_gamma_and_g(config.fit, glob),
        extra_status=extra,
        g_uncertainty=(glob.g_lo, glob.g_hi, glob.g_best) if glob.g_mode == "select" else None,
        gamma_sd_value=glob.gamma_sd if glob.gamma_sd == glob.gamma_sd else None,
        line_spread_mm=line_spread_of(glob),
    )
    res = MaterialFit(material=material, at=GlobalFitValues.of(glob), constrained=res.constrained, free=res.free)
    (coeffs,) = quadratic_coefficients(prepared, [meas])
    objective = objective_at_gamma(coeffs, glob.gamma, config.fit.lambda_)  # (channel, record)
    maps = [
        distance_maps(objective[c], prepared.g, prepared.mu_per_mm, prepared.alpha)
        for c in range(len(prepared.channel))
    ]
    out = rule.output
    with atomic_output(out["fit"]) as tmp_fit, atomic_output(out["similarity"]) as tmp_sim:
        write_material_fit_json(res, tmp_fit)
        write_similarity_json(tmp_sim, similarity_document(material, glob.gamma, prepared.channel, maps))
        save_figure(figure_best_fit(prepared, meas, res, glob.gamma), out["fig9"])
        save_figure(figure_distance_maps(maps, material), out["fig10"])


def result_provenance(
    config_data: Mapping[str, Any], store: str | Path, inputs: Mapping[str, Sequence[str | Path] | str | Path]
) -> Provenance:
    """The provenance of a measurement (:class:`stepedge.provenance.Provenance`): the software, the
    command, the digest of the validated config, the dictionary's setup and content digests (read from
    its verified attributes) and the SHA-256 of every input file (role -> paths)."""
    config = load_config(config_data)
    attrs = verify_store(store)
    files = {role: [paths] if isinstance(paths, (str, Path)) else list(paths) for role, paths in inputs.items()}
    return Provenance(
        software=software_versions(),
        command=workflow_command(),
        config_digest=config_digest(config.raw),
        dictionary_digest=str(attrs.get("digest")),
        dictionary_content_sha256=str(attrs.get("content_sha256")),
        inputs=input_files(files),
    )


def tables_stage(rule: Rule) -> None:
    """Table 1 (CSV, Markdown and JSON, the last two with the provenance of ``provenance_config``, the
    run's whole config; constrained and free g), runner-up records, Mitsuba 3 and pbrt-v4 media; with
    ``media_spectral_xml``, which needs every band's ``wavelength_nm``, also the spectral Mitsuba media as XML.

    ``rule``: input ``measurement``, ``fits`` (one per material), ``store``, ``chart_fit`` (optional: the
    chart fit, whose channels replace the step edge's constrained ones), and every other input is a
    measurement's input file by role (:data:`stepedge.pipeline.workflow.PROVENANCE_ROLES`), in the
    provenance's order; output ``csv``, ``markdown``, ``json``, ``free``, ``runner_up``, ``media_json``,
    ``media_xml``, ``media_pbrt`` and optionally ``media_spectral_xml``; params ``config``,
    ``provenance_config``.

    Raises
    ------
    ValueError
        ``media_spectral_xml`` given while a band has no ``wavelength_nm`` (naming the bands).
    """
    config = load_config(rule.params["config"])
    media_spectral_xml = rule.path("media_spectral_xml", of="output")
    wavelengths_nm = {b.name: b.wavelength_nm for b in config.bands}
    if media_spectral_xml is not None and None in wavelengths_nm.values():
        raise ValueError(
            f"bands: {[b for b, w in wavelengths_nm.items() if w is None]} have no wavelength_nm; "
            f"the spectral media ({media_spectral_xml}) need every band's centre wavelength"
        )
    inputs = {role: paths for role, paths in rule.input.items() if role not in _TABLES_OWN_INPUTS}
    provenance = result_provenance(rule.params["provenance_config"], rule.input["store"], inputs)
    glob = read_global_fit_json(rule.input["measurement"])
    at = GlobalFitValues.of(glob)
    parts = [read_material_fit_json(p) for p in rule.paths("fits")]
    for path, part in zip(rule.paths("fits"), parts, strict=True):
        if part.at != at:
            raise ValueError(
                f"{path}: fitted at another global fit ({part.at}) than {rule.input['measurement']} "
                f"({at}): refit the material"
            )
    constrained = [f for r in parts for f in r.constrained]
    chart_json = rule.path("chart_fit")
    if chart_json is not None:  # the channels the step edge left flat, as the chart fitted them
        chart = read_chart_fit_json(chart_json)
        if chart.at != at:
            raise ValueError(
                f"{chart_json}: fitted at another global fit ({chart.at}) than {rule.input['measurement']}"
            )
        from_chart = {(f.material, f.channel): f for f in chart.constrained}
        constrained = [from_chart.get((f.material, f.channel), f) for f in constrained]
    merged = measurement_result(glob, constrained, [f for r in parts for f in r.free])
    unit = config.export.scene_unit_mm
    codes = config.material_codes
    with contextlib.ExitStack() as stack:
        csv_tmp, md_tmp, json_tmp, free_tmp, runner_tmp, media_json_tmp, media_xml_tmp, pbrt_tmp = (
            stack.enter_context(atomic_output(rule.output[name]))
            for name in ("csv", "markdown", "json", "free", "runner_up", "media_json", "media_xml", "media_pbrt")
        )
        write_results_csv(merged, csv_tmp, codes=codes)
        write_results_markdown(merged, md_tmp, codes=codes, provenance=provenance)
        write_results_json(merged, json_tmp, provenance=provenance)
        write_results_csv(merged, free_tmp, which="free", codes=codes)
        write_runner_up_csv(merged, runner_tmp)
        write_mitsuba_json(merged, media_json_tmp, scene_unit_mm=unit, wavelengths_nm=wavelengths_nm)
        write_mitsuba_xml(merged, media_xml_tmp, scene_unit_mm=unit)
        if media_spectral_xml is not None:
            write_mitsuba_spectral_xml(
                merged, stack.enter_context(atomic_output(media_spectral_xml)), wavelengths_nm, scene_unit_mm=unit
            )
        write_pbrt_media(merged, pbrt_tmp, scene_unit_mm=unit, wavelengths_nm=wavelengths_nm)
