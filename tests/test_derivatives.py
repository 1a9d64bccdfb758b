"""The dictionary's record derivatives with respect to the setup parameters (stepedge.render.fastpath):
the albedos' exact from the records' own paths, the geometric ones by central differences on the
records' seeds, against records rendered apart at the moved parameter."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import tiny_data

from stepedge.config import load_config
from stepedge.render.fastpath import FastRenderer, PathSet, accumulate


def test_albedo_derivatives_of_the_accumulation_are_its_exact_derivatives():
    """The records are polynomials in the albedos: the derivatives equal a central difference to rounding."""
    rng = np.random.default_rng(5)
    n = 80
    hits = rng.integers(0, 9, n)
    hit_path = np.repeat(np.arange(n), hits)
    hit_x = np.concatenate([np.sort(rng.normal(0, 2.0, m)) for m in hits])
    ps = PathSet(
        weight=rng.uniform(0, 2, n), k=rng.integers(0, 30, n), hit_path=hit_path, hit_x=hit_x, n_paths=n, nan_paths=0
    )
    alphas, black, white = (0.4, 0.95), np.array([0.02, 0.3]), np.array([0.97, 0.8])
    mean, d_white, d_black = accumulate(ps, alphas, black, white, 12, 6.0, albedo_derivatives=True)
    np.testing.assert_array_equal(mean, accumulate(ps, alphas, black, white, 12, 6.0))
    h = 1e-5
    fd_w = (accumulate(ps, alphas, black, white + h, 12, 6.0) - accumulate(ps, alphas, black, white - h, 12, 6.0)) / (
        2 * h
    )
    fd_b = (accumulate(ps, alphas, black + h, white, 12, 6.0) - accumulate(ps, alphas, black - h, white, 12, 6.0)) / (
        2 * h
    )
    np.testing.assert_allclose(d_white, fd_w, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(d_black, fd_b, rtol=1e-6, atol=1e-9)
    assert np.abs(d_white).max() > 0.1 and np.abs(d_black).max() > 0.1


def _renderer(paths: int, passes: int, derivatives=(), **setup):
    data = tiny_data(integrator="fast", paths_per_set=paths, passes=passes)
    for section, values in setup.items():
        data["setup"].setdefault(section, {}).update(values)
    cfg = load_config(data)
    return FastRenderer(cfg.setup, cfg.render, (0.6, 0.99), derivatives)


def test_derivatives_leave_the_records_bytes_as_they_were():
    plain = _renderer(2048, 4).render_set(t_mm=0.5, g=0.4, mu_per_mm=3.0, seed=21)
    both = _renderer(2048, 4, ("reflector_white", "reflector_black", "thickness", "gel_thickness")).render_set(
        t_mm=0.5, g=0.4, mu_per_mm=3.0, seed=21
    )
    for name in ("mean", "stderr", "error_cov"):
        assert getattr(plain, name).tobytes() == getattr(both, name).tobytes()
    assert plain.derivatives is None and both.derivatives.shape == (2, 4, 3, plain.mean.shape[-1])


def test_geometric_sides_on_the_first_derivative_passes_and_the_albedos_on_every_pass():
    """With derivative_passes 2 of 8, a geometric derivative is the one a set of those 2 passes gives (the
    same pass seeds and paths per pass), bit for bit, while the albedos' use all 8 passes."""
    names = ("reflector_white", "thickness")
    part = _renderer(8 * 1024, 8, names, uncertainty={"derivative_passes": 2})
    part = part.render_set(t_mm=0.5, g=0.4, mu_per_mm=3.0, seed=5)
    first = _renderer(2 * 1024, 2, names).render_set(t_mm=0.5, g=0.4, mu_per_mm=3.0, seed=5)
    whole = _renderer(8 * 1024, 8, names, uncertainty={"derivative_passes": 8})
    whole = whole.render_set(t_mm=0.5, g=0.4, mu_per_mm=3.0, seed=5)
    assert part.derivatives[:, 1].tobytes() == first.derivatives[:, 1].tobytes()
    assert part.derivatives_stderr[:, 1].tobytes() == first.derivatives_stderr[:, 1].tobytes()
    assert part.derivatives[:, 0].tobytes() == whole.derivatives[:, 0].tobytes()
    assert part.derivatives[:, 1].tobytes() != whole.derivatives[:, 1].tobytes()
    assert part.mean.tobytes() == whole.mean.tobytes()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "section", "key", "nominal", "delta"),
    [
        ("thickness", None, None, 0.5, 0.04),
        ("gel_thickness", "gel", "thickness_mm", 0.02, 0.01),
    ],
)
def test_geometric_derivative_matches_records_rendered_apart(name, section, key, nominal, delta):
    """The derivative (central difference on the records' seeds) against the difference of two records
    rendered at the parameter moved by +-delta with seeds of their own: within 4.5 combined standard
    errors on every group of 4 pixels, and resolved (more than 4 standard errors from 0 somewhere)."""
    paths, passes = 1 << 18, 16
    every_pass = {"uncertainty": {"derivative_passes": passes}}
    deriv = _renderer(paths, passes, (name,), **every_pass).render_set(t_mm=0.5, g=0.4, mu_per_mm=3.0, seed=7)

    def moved(d: float):
        if section is None:
            return _renderer(paths, passes).render_set(t_mm=nominal + d, g=0.4, mu_per_mm=3.0, seed=1000 + int(d > 0))
        r = _renderer(paths, passes, **{section: {key: nominal + d}})
        return r.render_set(t_mm=0.5, g=0.4, mu_per_mm=3.0, seed=1000 + int(d > 0))

    up, down = moved(delta), moved(-delta)
    fd = (up.mean - down.mean) / (2 * delta)
    fd_se = np.sqrt(up.stderr**2 + down.stderr**2) / (2 * delta)
    d, d_se = deriv.derivatives[:, 0], deriv.derivatives_stderr[:, 0]
    # pixels in groups of 4 (the channels, the alphas apart); the groups' errors from the pixels' (bounded above)
    group = lambda v: v.reshape(*v.shape[:-1], -1, 4).mean(axis=-1)  # noqa: E731
    group_se = lambda v: np.sqrt((v.reshape(*v.shape[:-1], -1, 4) ** 2).mean(axis=-1))  # noqa: E731
    z = (group(d) - group(fd)) / np.hypot(group_se(d_se), group_se(fd_se))
    assert np.abs(z).max() < 4.5, z.round(2)
    assert np.abs(group(d)).max() > 4 * group_se(d_se).max()  # the derivative is resolved
