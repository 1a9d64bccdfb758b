"""The fitted materials as Mitsuba 3 media: ``results/mitsuba/media.json`` (``mi.load_dict``-ready
dicts with their unit), ``media.xml`` (a ``<scene>`` holding the ``<medium>``s) and, with every band's
wavelength, ``media_spectral.xml`` (the spectral media, for a spectral variant only).

Units. The dictionary's ``mu`` is per millimetre. A Mitsuba scene modelled in units of
``scene_unit_mm`` millimetres (1 for a scene in mm, 1000 for metres) needs
``sigma_t = mu_per_mm * scene_unit_mm`` per scene unit. Mitsuba is not imported here.

Bands. The three default channels are the measuring camera's own R, G, B bands, not sRGB
(:data:`stepedge.formats.tables.BANDS_NOTE`, written into both files); three bands are written as
``rgb`` values in the channel order. Any other number of bands (config ``bands``) gives one grey medium
per material and band, ``<material>_<band>``. With every band's centre wavelength (``wavelength_nm``) the
JSON document also holds ``spectral_media``: per material one medium whose ``sigma_t`` and ``albedo`` are
Mitsuba 3 ``spectrum`` values of ``[wavelength_nm, value]`` pairs, for a spectral variant
(``scalar_spectral``, ``llvm_ad_spectral``); Mitsuba interpolates linearly between the pairs, and the
first and last band's values are repeated at :data:`SPECTRAL_RANGE_NM` (the range a spectral variant
samples), so that a wavelength outside the measured bands gets the nearest band's value, not 0. The
same spectral media, one ``<medium id="<material>">`` each, are written as XML into a file of their own,
``media_spectral.xml`` (:func:`write_mitsuba_spectral_xml`): an RGB variant would load a ``spectrum`` of
wavelength:value pairs too, silently turned into sRGB, so they are kept out of ``media.xml``.

Trust. Every channel's status and intervals travel with the media: the JSON document holds, beside
each ``mi.load_dict``-ready medium, a ``channels`` list (status, confidence, the intervals of mu,
alpha, g, mu_a, mu_s and mu_s'); a channel whose status is not ``ok`` is marked ``"trusted": false``
and, in the XML, by a comment above its medium naming the channel and the reasons.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

from stepedge.fit.measurement import MeasurementResult
from stepedge.fit.results import g_constraint
from stepedge.formats.tables import BANDS_NOTE, Which, bands_note, channels_of, fits_by_material, fits_of

__all__ = [
    "SPECTRAL_RANGE_NM",
    "spectrum_pairs",
    "mitsuba_media",
    "mitsuba_spectral_media",
    "channel_trust",
    "mitsuba_document",
    "mitsuba_xml",
    "write_mitsuba_json",
    "write_mitsuba_xml",
    "write_mitsuba_spectral_xml",
    "read_mitsuba_json",
    "spectral_wavelengths",
]


#: The wavelengths (nm) a Mitsuba 3 spectral variant samples (MI_CIE_MIN, MI_CIE_MAX), the same as
#: pbrt-v4's (Lambda_min, Lambda_max).
SPECTRAL_RANGE_NM = (360.0, 830.0)


def mitsuba_media(
    result: MeasurementResult, which: Which = "constrained", scene_unit_mm: float = 1.0
) -> dict[str, dict[str, Any]]:
    """Mitsuba 3 ``homogeneous`` media, one per material, ready for ``mi.load_dict``.

    The extinction per scene unit, ``mu_per_mm * scene_unit_mm``, is ``scale`` times ``sigma_t``: Mitsuba 3
    reads an ``rgb`` value as a reflectance in [0, 1] (it refuses a larger one), so ``sigma_t`` holds the
    channels' extinctions divided by the largest, which is ``scale``. ``albedo`` is the fitted alpha; both
    as ``rgb`` in the dictionary's channel order; the phase function is ``hg`` with the material's ``g``.

    Raises
    ------
    ValueError
        If the channels of a material have different g (Mitsuba's hg takes one g): use the constrained
        fits, or a fixed g.
    """
    media: dict[str, dict[str, Any]] = {}
    for mat, fits in fits_by_material(result, which, scene_unit_mm, "Mitsuba 3").items():
        if len(fits) != 3:  # not three bands: one grey medium per band
            for f in fits:
                media[f"{mat}_{f.channel}"] = {
                    "type": "homogeneous",
                    "sigma_t": f.medium.mu_per_mm * scene_unit_mm,
                    "albedo": f.medium.alpha,
                    "phase": {"type": "hg", "g": f.medium.g},
                }
            continue
        sigma_t = [f.medium.mu_per_mm * scene_unit_mm for f in fits]
        scale = max(sigma_t)
        media[mat] = {
            "type": "homogeneous",
            "scale": scale,
            "sigma_t": {"type": "rgb", "value": [v / scale for v in sigma_t]},
            "albedo": {"type": "rgb", "value": [f.medium.alpha for f in fits]},
            "phase": {"type": "hg", "g": fits[0].medium.g},
        }
    return media


def spectrum_pairs(wavelengths_nm: Sequence[float], values: Sequence[float]) -> list[tuple[float, float]]:
    """``(wavelength_nm, value)`` pairs in increasing wavelength, the first and last value held out to
    :data:`SPECTRAL_RANGE_NM` (Mitsuba 3's and pbrt-v4's sampled range; both take a piecewise-linear
    spectrum as linear between its wavelengths, and pbrt-v4 as 0 outside them).

    Raises
    ------
    ValueError
        If two bands share a wavelength (a spectrum needs distinct ones).
    """
    if len(set(map(float, wavelengths_nm))) != len(wavelengths_nm):
        raise ValueError(
            f"bands: two bands share a wavelength_nm ({sorted(map(float, wavelengths_nm))}); a spectrum "
            "needs distinct ones"
        )
    pairs = sorted((float(w), float(v)) for w, v in zip(wavelengths_nm, values))
    lo, hi = SPECTRAL_RANGE_NM
    if pairs[0][0] > lo:
        pairs.insert(0, (lo, pairs[0][1]))
    if pairs[-1][0] < hi:
        pairs.append((hi, pairs[-1][1]))
    return pairs


def _spectrum(wavelengths_nm: list[float], values: list[float]) -> dict[str, Any]:
    """A Mitsuba 3 ``spectrum`` of ``[wavelength_nm, value]`` pairs (:func:`spectrum_pairs`)."""
    return {"type": "spectrum", "value": [[w, v] for w, v in spectrum_pairs(wavelengths_nm, values)]}


def mitsuba_spectral_media(
    result: MeasurementResult,
    wavelengths_nm: Mapping[str, float],
    which: Which = "constrained",
    scene_unit_mm: float = 1.0,
) -> dict[str, dict[str, Any]]:
    """Per material a Mitsuba 3 ``homogeneous`` medium for a spectral variant: ``sigma_t`` (over
    ``scale``, as in :func:`mitsuba_media`) and ``albedo`` as ``spectrum`` values at the bands' centre
    wavelengths ``wavelengths_nm`` (band name -> nm; module docstring).

    Raises
    ------
    ValueError
        If a band lacks its wavelength, two bands share one, or the channels of a material have
        different g.
    """
    media: dict[str, dict[str, Any]] = {}
    for mat, fits in fits_by_material(result, which, scene_unit_mm, "Mitsuba 3").items():
        missing = [f.channel for f in fits if wavelengths_nm.get(f.channel) is None]
        if missing:
            raise ValueError(f"bands: {missing} have no wavelength_nm; a spectrum needs every band's centre wavelength")
        wl = [float(wavelengths_nm[f.channel]) for f in fits]
        sigma_t = [f.medium.mu_per_mm * scene_unit_mm for f in fits]
        scale = max(sigma_t)
        media[mat] = {
            "type": "homogeneous",
            "scale": scale,
            "sigma_t": _spectrum(wl, [v / scale for v in sigma_t]),
            "albedo": _spectrum(wl, [f.medium.alpha for f in fits]),
            "phase": {"type": "hg", "g": fits[0].medium.g},
        }
    return media


def channel_trust(result: MeasurementResult, which: Which = "constrained") -> dict[str, list[dict[str, Any]]]:
    """Per material, every channel's status and intervals (the order of the media's rgb values)."""
    out: dict[str, list[dict[str, Any]]] = {}
    constrained = g_constraint(result, which) is not None  # one g for all: no channel's own
    for f in fits_of(result, which):
        u = f.uncertainty
        refined = {"mu_per_mm": u.refined.mu_per_mm, "alpha": u.refined.alpha}
        if not constrained:
            refined["g"] = u.refined.g
        out.setdefault(f.material, []).append(
            {
                "channel": f.channel,
                "status": list(f.status),
                "trusted": f.status == ("ok",),
                "confidence": u.confidence,
                "intervals": {q: [v.lo, v.hi] for q, v in u.intervals.items()},
                "refined": refined,
            }
        )
    return out


def spectral_wavelengths(
    result: MeasurementResult, wavelengths_nm: Mapping[str, float | None] | None, which: Which = "constrained"
) -> dict[str, float] | None:
    """Every channel's centre wavelength in nm (channel order), or None where a channel has none: the
    spectral exports are written only then."""
    channels = channels_of(result, which)
    if not wavelengths_nm or any(wavelengths_nm.get(c) is None for c in channels):
        return None
    return {c: float(wavelengths_nm[c]) for c in channels}  # type: ignore[arg-type]


def _g_constrained(result: MeasurementResult, which: Which) -> dict[str, Any] | None:
    gc = g_constraint(result, which)
    return None if gc is None else dataclasses.asdict(gc)


def mitsuba_document(
    result: MeasurementResult,
    which: Which = "constrained",
    scene_unit_mm: float = 1.0,
    wavelengths_nm: Mapping[str, float | None] | None = None,
) -> dict[str, Any]:
    """Media plus their unit, bands and trust: ``{"scene_unit_mm", "sigma_t_unit", "bands", "gamma",
    "g_constrained", "media": {...}, "channels": {material: [...]}}`` (``g_constrained``: the g the fits
    share and its selection interval, null with g free or per material); with every band's wavelength
    (``wavelengths_nm``, band name -> nm) also ``"wavelength_nm"`` and ``"spectral_media"``
    (:func:`mitsuba_spectral_media`)."""
    doc = {
        "scene_unit_mm": scene_unit_mm,
        "sigma_t_unit": f"1/scene unit (scene unit = {scene_unit_mm:g} mm); extinction = scale * sigma_t",
        "bands": bands_note(channels_of(result, which)),
        "gamma": result.gamma,
        "g_constrained": _g_constrained(result, which),
        "media": mitsuba_media(result, which, scene_unit_mm),
        "channels": channel_trust(result, which),
    }
    wl = spectral_wavelengths(result, wavelengths_nm, which)
    if wl is not None:
        doc["wavelength_nm"] = wl
        doc["spectral_media"] = mitsuba_spectral_media(result, wl, which, scene_unit_mm)
    return doc


def _xml_id(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.-]", "_", name)
    return s if re.match(r"[A-Za-z_]", s) else f"m_{s}"


def _xml_value(name: str, v: Any) -> str:
    """One medium parameter as Mitsuba 3 XML: a float, an ``rgb`` or a ``spectrum`` (``wl:value`` pairs)."""
    if not isinstance(v, Mapping):
        return f'        <float name="{name}" value="{float(v)!r}"/>'
    if v["type"] == "spectrum":
        pairs = ", ".join(f"{float(w)!r}:{float(x)!r}" for w, x in v["value"])
        return f'        <spectrum name="{name}" value="{pairs}"/>'
    return f'        <rgb name="{name}" value="{", ".join(repr(float(x)) for x in v["value"])}"/>'


def mitsuba_xml(
    media: Mapping[str, Mapping[str, Any]],
    scene_unit_mm: float = 1.0,
    trust: Mapping[str, list[Mapping[str, Any]]] | None = None,
    bands: str | None = None,
) -> str:
    """Mitsuba 3 XML equivalent of :func:`mitsuba_media` or :func:`mitsuba_spectral_media` (a
    ``<scene>`` holding the ``<medium>``s); with ``trust`` (:func:`channel_trust`) an untrusted channel
    gets a comment above its medium; ``bands`` says what the channels are (default: the camera's R,
    G, B, :func:`stepedge.formats.tables.bands_note`). Spectral media (``spectrum`` values) get a note
    saying so in place of the rgb one: their values are at the bands' centre wavelengths in nm."""
    spectral = any(
        isinstance(m.get("sigma_t"), Mapping) and m["sigma_t"].get("type") == "spectrum" for m in media.values()
    )
    out = [
        '<scene version="3.0.0">',
        f"    <!-- extinction per scene unit = scale * sigma_t; scene unit = {scene_unit_mm:g} mm "
        f"(scale * sigma_t = mu [1/mm] * {scene_unit_mm:g}) -->",
    ]
    if spectral:
        out += [
            "    <!-- spectral media, for a spectral variant (scalar_spectral, llvm_ad_spectral) only: sigma_t and "
            "albedo are spectrum values, wavelength [nm]:value pairs at the bands' centre wavelengths, linear "
            f"in between, the end values held out to {SPECTRAL_RANGE_NM[0]:g} and {SPECTRAL_RANGE_NM[1]:g} nm -->",
            f"    <!-- bands: {bands or BANDS_NOTE} -->",
        ]
    else:
        out.append(f"    <!-- rgb channels: {bands or BANDS_NOTE} -->")
    for name, m in media.items():
        mat = max((t for t in (trust or {}) if name == t or name.startswith(f"{t}_")), key=len, default=name)
        for ch in (trust or {}).get(mat, []):
            if not ch["trusted"]:
                iv = ch["intervals"]
                out.append(
                    f"    <!-- NOT TRUSTED: {mat} channel {ch['channel']}: {', '.join(ch['status'])}; "
                    f"{100 * ch['confidence']:g} % intervals mu [{iv['mu_per_mm'][0]:.4g}, {iv['mu_per_mm'][1]:.4g}] "
                    f"1/mm, alpha [{iv['alpha'][0]:.6g}, {iv['alpha'][1]:.6g}] -->"
                )
        out += [f'    <medium type="homogeneous" id={quoteattr(_xml_id(name))}>']
        if "scale" in m:
            out.append(_xml_value("scale", m["scale"]))
        out += [
            _xml_value("sigma_t", m["sigma_t"]),
            _xml_value("albedo", m["albedo"]),
            '        <phase type="hg">',
            f'            <float name="g" value="{float(m["phase"]["g"])!r}"/>',
            "        </phase>",
            "    </medium>",
        ]
    out.append("</scene>")
    return "\n".join(out) + "\n"


def write_mitsuba_json(
    result: MeasurementResult,
    path: str | Path,
    which: Which = "constrained",
    scene_unit_mm: float = 1.0,
    wavelengths_nm: Mapping[str, float | None] | None = None,
) -> None:
    """Write :func:`mitsuba_document` as JSON."""
    Path(path).write_text(json.dumps(mitsuba_document(result, which, scene_unit_mm, wavelengths_nm), indent=1))


def read_mitsuba_json(path: str | Path) -> dict[str, Any]:
    """Read what :func:`write_mitsuba_json` wrote."""
    return json.loads(Path(path).read_text())


def write_mitsuba_xml(
    result: MeasurementResult, path: str | Path, which: Which = "constrained", scene_unit_mm: float = 1.0
) -> None:
    """Write :func:`mitsuba_xml` for the result's media."""
    Path(path).write_text(
        mitsuba_xml(
            mitsuba_media(result, which, scene_unit_mm),
            scene_unit_mm,
            channel_trust(result, which),
            bands_note(channels_of(result, which)),
        )
    )


def write_mitsuba_spectral_xml(
    result: MeasurementResult,
    path: str | Path,
    wavelengths_nm: Mapping[str, float | None],
    which: Which = "constrained",
    scene_unit_mm: float = 1.0,
) -> None:
    """Write :func:`mitsuba_xml` for the result's spectral media (:func:`mitsuba_spectral_media`), one
    ``<medium id="<material>">`` each, for a spectral variant.

    Raises
    ------
    ValueError
        As :func:`mitsuba_spectral_media`: a band without its wavelength (naming the bands), two bands
        sharing one, or a material whose channels have different g.
    """
    media = mitsuba_spectral_media(result, wavelengths_nm, which, scene_unit_mm)  # type: ignore[arg-type]
    channels = channels_of(result, which)
    note = (
        f"{len(channels)} band(s), each value placed at its band's centre wavelength (the band's width is not "
        "modelled): " + ", ".join(f"{c} {float(wavelengths_nm[c]):g} nm" for c in channels)
    )  # type: ignore[arg-type]
    Path(path).write_text(mitsuba_xml(media, scene_unit_mm, channel_trust(result, which), note))
