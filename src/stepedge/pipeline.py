"""Stage entry points: one function per Snakemake rule, mapping files in to files out.

Each function reads its inputs, calls the pure library functions of its stage and writes every
output atomically (a temporary name, renamed when complete), so a failed or interrupted job leaves
nothing behind. Rule scripts in ``scripts/`` call exactly one of these; they can also be called by
hand to debug a stage.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from pathlib import Path
from typing import Any, Mapping, Sequence

from stepedge.config import Config, load_config
from stepedge.io import atomic_output

__all__ = [
    "atomic_output",
    "effective_config",
    "reflector_albedos_from_calibration",
    "calibrate_stage",
    "extract_material_stage",
    "fit_inputs",
    "fit_global_stage",
    "fit_material_stage",
    "tables_stage",
    "render_back_stage",
]


def reflector_albedos_from_calibration(calibration: Mapping[str, Any]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    refl = calibration["reflector"]
    white = tuple(float(v) for v in refl["white_rgb"])
    black = tuple(float(v) for v in refl["black_rgb"])
    for name, rgb in (("white_rgb", white), ("black_rgb", black)):
        if len(rgb) != 3 or not all(0.0 <= v <= 1.0 for v in rgb):
            raise ValueError(f"calibration reflector.{name} must be three albedos in [0, 1], got {rgb}")
    return white, black


def effective_config(data: Mapping[str, Any], calibration_json: str | Path | None = None) -> Config:
    """The configuration with the calibrated reflector albedos when ``albedo_source`` is calibration."""
    config = load_config(data)
    if config.albedo_source != "calibration":
        return config
    if calibration_json is None:
        raise ValueError("setup.reflector.albedo_source is 'calibration' but no calibration JSON was given")
    from stepedge.calibration import load_calibration_json

    white, black = reflector_albedos_from_calibration(load_calibration_json(calibration_json))
    return dataclasses.replace(config, setup=config.setup.replace_reflector(white, black))  # type: ignore[arg-type]


def calibrate_stage(config_data: Mapping[str, Any], calibration_json: str | Path, flat_field_npz: str | Path,
                    linearity_png: str | Path, flat_field_png: str | Path) -> None:
    """Calibration (Sect. 5.2): colour checker, flat field and bare reflector from the calibration sheet."""
    from stepedge.calibration import (
        CalibrationConfig,
        calibrate_from_sheet,
        calibration_to_dict,
        save_flat_field_npz,
    )
    from stepedge.plots import figure_flat_field, figure_linearity, save_figure
    from stepedge.samples import load_calibration_sheet

    config = load_config(config_data)
    if config.calibration_sheet_path is None:
        raise ValueError("calibration_sheet: no calibration sheet configured")
    sheet = load_calibration_sheet(config.calibration_sheet_path)
    cal = calibrate_from_sheet(sheet, CalibrationConfig.from_mapping(config.raw["calibration"]))
    cal_dict = calibration_to_dict(cal)
    with atomic_output(flat_field_npz) as tmp_npz, atomic_output(calibration_json) as tmp_json:
        # np.savez appends .npz to names without it; the temporary name keeps the suffix
        save_flat_field_npz(tmp_npz, cal.flat_field)
        tmp_json.write_text(json.dumps(cal_dict, indent=2))
        save_figure(figure_linearity(cal_dict), linearity_png)
        save_figure(figure_flat_field(cal.flat_field.relative, cal_dict), flat_field_png)


def extract_material_stage(config_data: Mapping[str, Any], material: str, calibration_json: str | Path | None,
                           flat_field_npz: str | Path | None, profiles_csv: str | Path,
                           qa_dir: str | Path) -> None:
    """Profiles of one material (Sect. 4, 5.5): every capture extracted, QA plot each, captures combined."""
    import numpy as np

    from stepedge.profile import (
        CombinedProfile,
        ProfileConfig,
        combine_captures,
        extract_profile_from_file,
        plot_profile_qa,
        profiles_to_frame,
        user_profile_to_grid,
    )
    from stepedge.samples import load_profile_sheet, load_sample_sheet

    config = load_config(config_data)
    if config.samples_path is None:
        raise ValueError("samples: no sample sheet configured")
    rec = config.setup.record
    pconf = ProfileConfig.from_mapping({**config.raw["profile"], "crop_mm": [rec.width_mm, rec.height_mm],
                                        "record_pixels": rec.pixels})
    combined: list[CombinedProfile] = []
    with atomic_output(qa_dir) as qa_tmp:  # the QA plots and the profiles appear together or not at all
        qa_tmp.mkdir()
        if config.sample_input == "profiles":
            sheet, user_profiles = load_profile_sheet(config.samples_path, config.materials)
            by_row = dict(zip(sheet.rows, user_profiles))
        else:
            sheet = load_sample_sheet(config.samples_path, config.materials)
            from stepedge.calibration import load_calibration_json, load_flat_field_npz

            if calibration_json is None:
                raise ValueError("raw captures need a calibration (calibration_sheet)")
            cal = load_calibration_json(calibration_json)
            flat = load_flat_field_npz(flat_field_npz) if flat_field_npz else None
        samples = [(m, t) for m, t in sheet.samples() if m == material]
        if not samples:
            raise ValueError(f"{sheet.path}: no rows for material {material!r}")
        for _, t in samples:
            extracted = []
            for row in sheet.captures(material, t):
                if config.sample_input == "profiles":
                    up = by_row[row]
                    rgb = user_profile_to_grid(up.x_mm, up.rgb, rec.pixels, rec.width_mm)
                    extracted.append(_profile_from_grid(rgb, rec.x_mm(), str(row.path)))
                else:
                    prof = extract_profile_from_file(row.path, cal, flat, pconf)
                    plot_profile_qa(qa_tmp / f"t{t:g}mm_capture-{row.capture}.png", prof,
                                    title=f"{material}, t = {t:g} mm, capture {row.capture} ({Path(row.path).name})")
                    extracted.append(prof)
            combined.append(combine_captures(extracted, t, sd=pconf.sd))
        frame = profiles_to_frame(combined)
        if not np.isfinite(frame[["R", "G", "B"]].to_numpy()).all():
            raise ValueError(f"{material}: extracted profile holds non-finite values")
        with atomic_output(profiles_csv) as tmp:
            frame.to_csv(tmp, index=False, float_format="%.7g")


def _profile_from_grid(rgb: Any, x_mm: Sequence[float], source: str) -> Any:
    """A user-given profile already on the dictionary grid, as an ExtractedProfile (no crop, no edge)."""
    import numpy as np

    from stepedge.profile import ExtractedProfile

    rgb = np.asarray(rgb, float)
    return ExtractedProfile(x_mm=np.asarray(x_mm), rgb=rgb, se_rgb=np.zeros_like(rgb), edge=None,  # type: ignore[arg-type]
                            pixel_pitch_um=float("nan"), source=source)


# ------------------------------------------------------------------------------------------ fit


def _checked_dictionary(config_data: Mapping[str, Any], store: str | Path, calibration_json: str | Path | None):
    """Open the dictionary, refusing one whose setup digest differs from this config and calibration."""
    from stepedge.dictionary import open_dictionary, setup_digest

    config = effective_config(config_data, calibration_json)
    return config, open_dictionary(store, expected_digest=setup_digest(config))


def fit_inputs(config: Config, d: Any):
    """(FitConfig, PreparedDictionary) of a config's fit section over an open dictionary."""
    from stepedge.fit import FitConfig, prepare_dictionary

    fc = FitConfig.from_mapping(config.raw["fit"])
    prepared = prepare_dictionary(d.records, t_mm=d.t_mm, g=d.g, mu_per_mm=d.mu_per_mm, alpha=d.alpha,
                                  channel=d.channels, x_mm=d.x_mm, stderr=d.stderr, wavelet=fc.wavelet,
                                  wavelet_level=fc.wavelet_level, threshold_sigmas=fc.threshold_sigmas)
    return fc, prepared


def _measurements(materials: Sequence[str], profile_csvs: Sequence[str | Path]):
    import numpy as np

    from stepedge.export import read_measurement_csv

    if len(materials) != len(profile_csvs):
        raise ValueError(f"{len(materials)} materials but {len(profile_csvs)} profile files")
    out = []
    for m, p in zip(materials, profile_csvs):
        meas = read_measurement_csv(p, m)
        if not np.isfinite(meas.profiles).all():
            raise ValueError(f"{p}: profile of {m} holds NaN or infinite values")
        out.append(meas)
    return out


def fit_global_stage(config_data: Mapping[str, Any], store: str | Path, calibration_json: str | Path | None,
                     materials: Sequence[str], profile_csvs: Sequence[str | Path], measurement_json: str | Path,
                     gamma_png: str | Path) -> None:
    """The global part of the measurement: gamma by Eq. 3 and g by Eq. 4 over all materials and channels."""
    from stepedge.export import write_results_json
    from stepedge.fit import fit_measurements
    from stepedge.plots import figure_gamma_curve, save_figure

    config, d = _checked_dictionary(config_data, store, calibration_json)
    fc, prepared = fit_inputs(config, d)
    result = fit_measurements(prepared, _measurements(materials, profile_csvs), fc)
    with atomic_output(measurement_json) as tmp:
        write_results_json(result, tmp)
        save_figure(figure_gamma_curve(result), gamma_png)


def fit_material_stage(config_data: Mapping[str, Any], store: str | Path, calibration_json: str | Path | None,
                       material: str, profile_csv: str | Path, measurement_json: str | Path,
                       fit_json: str | Path, fig9_png: str | Path, fig10_png: str | Path,
                       similarity_json: str | Path) -> None:
    """One material at the global gamma and g (Eq. 1), with its Fig. 9 and Fig. 10 and similarity check."""
    from stepedge.export import read_results_json, write_results_json
    from stepedge.fit import fit_measurements, objective_at_gamma, quadratic_coefficients
    from stepedge.plots import figure_best_fit, figure_distance_maps, save_figure
    from stepedge.similarity import distance_maps, similarity_deviation

    config, d = _checked_dictionary(config_data, store, calibration_json)
    fc, prepared = fit_inputs(config, d)
    glob = read_results_json(measurement_json)
    fixed = dataclasses.replace(fc, gamma_mode="fixed", gamma_value=glob.gamma,
                                g_mode="fixed" if fc.g_mode != "free" else "free", g_value=glob.g_selected)
    (meas,) = _measurements([material], [profile_csv])
    res = fit_measurements(prepared, [meas], fixed)
    res = dataclasses.replace(res, gamma_grid=glob.gamma_grid, gamma_objective=glob.gamma_objective,
                              g_grid=glob.g_grid, g_objective=glob.g_objective, g_selected=glob.g_selected)
    (coeffs,) = quadratic_coefficients(prepared, [meas])
    objective = objective_at_gamma(coeffs, glob.gamma, fc.lambda_)  # (channel, record)
    sim: dict[str, Any] = {"material": material, "gamma": glob.gamma, "channels": {}}
    maps = []
    for c, name in enumerate(prepared.channel):
        m = distance_maps(objective[c], prepared.g, prepared.mu_per_mm, prepared.alpha)
        dev = similarity_deviation(m)
        maps.append(m)
        sim["channels"][name] = {
            "best": {"g": float(m.g[m.best_g_index]), "mu_per_mm": float(m.min_mu_per_mm[m.best_g_index]),
                     "alpha": float(m.min_alpha[m.best_g_index])},
            "per_g_minima": [{"g": float(g), "mu_per_mm": float(mu), "alpha": float(a), "distance": float(v)}
                             for g, mu, a, v in zip(m.g, m.min_mu_per_mm, m.min_alpha, m.min_distance)],
            "deviation_from_similarity": dataclasses.asdict(dev),
        }
    with atomic_output(fit_json) as tmp_fit, atomic_output(similarity_json) as tmp_sim:
        write_results_json(res, tmp_fit)
        tmp_sim.write_text(json.dumps(sim, indent=1))
        save_figure(figure_best_fit(prepared, meas, res, glob.gamma, fc), fig9_png)
        save_figure(figure_distance_maps(maps, material), fig10_png)


def tables_stage(config_data: Mapping[str, Any], measurement_json: str | Path, fit_jsons: Sequence[str | Path],
                 table_csv: str | Path, table_md: str | Path, table_json: str | Path, free_csv: str | Path,
                 runner_up_csv: str | Path, media_json: str | Path, media_xml: str | Path) -> None:
    """Table 1 (CSV, Markdown, JSON; constrained and free g), runner-up records, Mitsuba 3 media."""
    from stepedge.export import (
        read_results_json,
        runner_up_frame,
        write_mitsuba_json,
        write_mitsuba_xml,
        write_results_csv,
        write_results_json,
        write_results_markdown,
    )

    config = load_config(config_data)
    glob = read_results_json(measurement_json)
    parts = [read_results_json(p) for p in fit_jsons]
    merged = dataclasses.replace(glob, constrained=tuple(f for r in parts for f in r.constrained),
                                 free=tuple(f for r in parts for f in r.free))
    unit = float(config.raw["export"]["scene_unit_mm"])
    codes = dict(config.raw["material_codes"])
    with contextlib.ExitStack() as stack:
        tmp = [stack.enter_context(atomic_output(p)) for p in
               (table_csv, table_md, table_json, free_csv, runner_up_csv, media_json, media_xml)]
        write_results_csv(merged, tmp[0], codes=codes)
        write_results_markdown(merged, tmp[1], codes=codes)
        write_results_json(merged, tmp[2])
        write_results_csv(merged, tmp[3], which="free", codes=codes)
        runner_up_frame(merged).to_csv(tmp[4], index=False, float_format="%.10g")
        write_mitsuba_json(merged, tmp[5], scene_unit_mm=unit)
        write_mitsuba_xml(merged, tmp[6], scene_unit_mm=unit)


# ----------------------------------------------------------------------------------- validation


def render_back_stage(config_data: Mapping[str, Any], calibration_json: str | Path | None, fit_json: str | Path,
                      profile_csv: str | Path, material: str, rendered_csv: str | Path,
                      figure_png: str | Path) -> None:
    """Thin-material validation (Sect. 6.1): the fitted parameters rendered back in the virtual setup,
    with fresh paths, over the measured profiles scaled by gamma; the RMS difference per channel and
    thickness goes into the CSV."""
    import numpy as np
    import pandas as pd

    from stepedge.export import read_measurement_csv, read_results_json
    from stepedge.fastpath import FastRenderer, set_seed
    from stepedge.plots import figure_render_back, save_figure

    config = effective_config(config_data, calibration_json)
    res = read_results_json(fit_json)
    meas = read_measurement_csv(profile_csv, material)
    fits = [f for f in res.constrained if f.material == material]
    if len(fits) != len(meas.channel):
        raise ValueError(f"{fit_json}: expected {len(meas.channel)} channel fits of {material}, got {len(fits)}")
    seed = config.render.seed + 1  # independent of the dictionary's paths
    rendered = np.empty_like(meas.profiles)
    stderr = np.empty_like(meas.profiles)
    for c, fit in enumerate(fits):
        renderer = FastRenderer(config.setup, config.render, [fit.alpha])
        for k, t in enumerate(meas.thickness_mm):
            out = renderer.render_set(t, fit.mu_per_mm, fit.g, set_seed(seed, t, fit.g, fit.mu_per_mm))
            rendered[k, c] = out.mean[0, c]
            stderr[k, c] = out.stderr[0, c]
    rows = []
    for k, t in enumerate(meas.thickness_mm):
        for i, x in enumerate(meas.x_mm):
            rows.append({"thickness_mm": t, "x_mm": x,
                         **{ch: rendered[k, c, i] for c, ch in enumerate(meas.channel)},
                         **{f"{ch}_stderr": stderr[k, c, i] for c, ch in enumerate(meas.channel)},
                         **{f"{ch}_measured_x_gamma": res.gamma * meas.profiles[k, c, i]
                            for c, ch in enumerate(meas.channel)}})
    frame = pd.DataFrame(rows)
    with atomic_output(rendered_csv) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.7g")
        save_figure(figure_render_back(meas, rendered, res.gamma, fits), figure_png)
