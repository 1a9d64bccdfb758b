"""Rules assemble_dictionary and plot_dictionary: the checked shards into one Zarr store, and Fig. 7."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from stepedge.config import Config
from stepedge.formats.store import DictionaryError, open_dictionary, read_shard, write_store
from stepedge.pipeline.common import effective_config
from stepedge.plots.common import save_figure
from stepedge.plots.dictionary import figure_dictionary_subset
from stepedge.render.dictionary import (
    channel_names,
    config_shard_ranges,
    derivative_parameters,
    setup_digest,
    store_attributes,
)

if TYPE_CHECKING:
    from stepedge.pipeline.stage import Rule

__all__ = ["assemble_store", "assemble_dictionary_stage", "plot_dictionary_stage"]


def assemble_store(config: Config, shard_paths: Sequence[str | Path], store_path: str | Path) -> None:
    """Check all shards and write the chunked Zarr v3 dictionary atomically.

    Every bad shard (missing, truncated, corrupt, from another setup, the wrong records, non-finite
    values) is named in the error and removed, so that a rerun re-renders it. Nothing is left at
    ``store_path`` unless every shard is good; an existing store there is replaced only after the new
    one is complete.
    """
    ranges = config_shard_ranges(config)
    if len(shard_paths) != len(ranges):
        raise DictionaryError(f"expected {len(ranges)} shard files, got {len(shard_paths)}")
    shape = config.grid.shape
    n_pix = config.setup.record.pixels
    n_ch = len(channel_names(config))
    records = np.full((*shape, n_ch, n_pix), np.nan, np.float32)
    stderr = np.full_like(records, np.nan)
    error_cov = np.full((*shape, n_ch, 3), np.nan, np.float32)
    nan_samples = np.zeros(shape, np.int64)
    flat_records = records.reshape(-1, n_ch, n_pix)
    flat_stderr = stderr.reshape(-1, n_ch, n_pix)
    flat_cov = error_cov.reshape(-1, n_ch, 3)
    flat_nan = nan_samples.reshape(-1)
    params = derivative_parameters(config)
    n_d = len(params)
    derivs = np.full((*shape, n_d, n_ch, n_pix), np.nan, np.float32) if n_d else None
    flat_derivs = None if derivs is None else derivs.reshape(-1, n_d, n_ch, n_pix)
    digest = setup_digest(config)
    bad: list[str] = []
    for (start, stop), p in zip(ranges, shard_paths):
        try:
            shard = read_shard(
                p, digest=digest, start=start, stop=stop, n_pixels=n_pix, n_channels=n_ch, n_derivatives=n_d
            )
        except DictionaryError as exc:
            bad.append(str(exc))
            Path(p).unlink(missing_ok=True)  # our own intermediate: removed so that a rerun re-renders it
            continue
        flat_records[start:stop] = shard.mean
        flat_stderr[start:stop] = shard.stderr
        flat_cov[start:stop] = shard.error_cov
        flat_nan[start:stop] = shard.nan_samples
        if flat_derivs is not None:
            flat_derivs[start:stop] = shard.derivatives
    if bad:
        raise DictionaryError(
            f"{len(bad)} bad shard file(s), removed (rerun the workflow to re-render them): " + "\n  ".join(bad)
        )
    coordinates = {
        "t": np.array(config.grid.t_mm),
        "g": np.array(config.grid.g),
        "mu": np.array(config.grid.mu_per_mm),
        "alpha": np.array(config.grid.alpha),
        "channel": np.arange(n_ch),
        "pixel": config.setup.record.x_mm(),
    }
    write_store(
        store_path,
        records=records,
        stderr=stderr,
        error_cov=error_cov,
        nan_samples=nan_samples,
        coordinates=coordinates,
        attrs=store_attributes(config),
        derivatives=derivs,
        derivative_parameters=params,
    )


def assemble_dictionary_stage(rule: Rule) -> None:
    """Rule assemble_dictionary: the shards (``input["shards"]``) into the store (``output["store"]``), with
    the calibrated reflector albedos of ``input["calibration"]`` where the setup takes them from there."""
    config = effective_config(rule.params["config"], rule.path("calibration"), rule.path("reflector"))
    assemble_store(config, rule.paths("shards"), rule.output["store"])


def plot_dictionary_stage(rule: Rule) -> None:
    """Rule plot_dictionary: the Fig. 7-style overview (``output["figure"]``) of a subset of the store
    (``input["store"]``)."""
    save_figure(figure_dictionary_subset(open_dictionary(rule.input["store"])), rule.output["figure"])
