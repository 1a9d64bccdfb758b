"""Fast dictionary renderer: one path set per (t, g, mu) serves every albedo and every channel.

Two properties of the virtual setup make this exact (no approximation beyond Monte Carlo noise):

* **Albedo reuse.** In the grey homogeneous slab a path's geometry does not depend on the
  single-scattering albedo: its throughput carries ``alpha**k`` for ``k`` scattering events and
  nothing else depends on alpha. Paths are traced without absorption and weighted by ``alpha**k``
  for every alpha of the grid (a histogram over k times a Vandermonde matrix ``alpha**k``).
* **Shift invariance.** Everything but the reflector is laterally homogeneous, so a path started at
  lateral position ``s`` that hits the reflector at offsets ``d_1..d_n`` from its start has weight
  ``W * prod_i rho(s + d_i)``, with ``rho`` the step reflector (black for x < 0, white for x > 0).
  As a function of ``s`` this is a step function with at most ``n`` steps (it only depends on how
  many hits land on black): ``b**m(s) * w**(n - m(s))``. Its integral over each pixel's width (the
  start is uniform within a pixel) is formed exactly from the breakpoints with a difference array
  and a cumulative sum; every path thereby contributes to every pixel. The calibrated black and
  white albedos of each channel (each band of ``bands``) enter only here, so one path set serves
  every band. A band's factor depends only on a term's exponents of b and w, so the terms are grouped
  by (pixel column, exponents) and summed over alpha once for all bands; a band then only weighs the
  groups (:func:`accumulate`): N bands cost one trace and one grouping, plus N small weighings.

What is traced (:class:`FastTracer`, pure Dr.Jit/Mitsuba array code, a lane per path at a time; LLVM and
CUDA variants): an orthographic camera ray straight down at x = 0 into the layer stack of
:func:`stepedge.render.setup.stack_interfaces`, whose planes (the reflector's base at z = 0, its coating if
glossy, gel/sample, sample/gel, gel/glass, glass/air) are intersected analytically: a lane knows the
layer it is in, so its next plane is the one below or above it, at ``(z_plane - z) / d_z``. Hits
beyond the layers' lateral extent (``setup.lateral_extent_mm``) miss, as in the scene. At a plane the
lane calls that plane's own Mitsuba BSDF (``dielectric``, the rough interfaces of
:mod:`stepedge.render.microfacet` or ``roughdielectric``, ``diffuse``; the same
dicts as the volpath scene, :mod:`stepedge.render.scene`) through a BSDF pointer array. In the sample layer
Mitsuba's homogeneous medium samples the free flight (``sample_interaction``, sigma_t = mu) and its
HG phase function the new direction. Stock ``volpath`` (and this renderer before) pays a full
``scene.ray_intersect`` per step; the analytic planes bring a step close to the cost of the sampling
itself (``benchmarks/bench_fastpath.py`` prints the cost per event against a stripped kernel). The
reflector's base is a Lambertian BSDF with albedo 1 (its albedo is factored out; the lateral position
of every base hit is recorded). A glossy reflector's coating is an albedo-free rough dielectric
interface above the base, so the albedo factoring holds for it too. There is no next-event
estimation (every shadow ray would be blocked by a dielectric interface); a path that escapes the
stack picks up the environment emitter's radiance for its direction (ring or constant), divided by
:func:`stepedge.render.setup.white_reference`.

One kernel per job: everything that changes between path sets and passes (seed, plane heights,
mu, g, the albedo bound of Russian roulette, the hit buffer's capacity) enters the traced kernel as
an opaque Dr.Jit value, so Dr.Jit compiles (or loads from its cache) one trace kernel per tracer
whatever the number of sets and passes (:func:`stepedge.render.scene.kernel_census` counts them).

Depth semantics (as stock ``volpath``): ``depth`` counts medium scattering events and surface
interactions (interfaces and reflector), the first refraction into the glass included; a path
contributes only if it escapes with ``depth < max_depth``. Russian roulette (off unless
``render.rr_depth < render.max_depth``) starts once ``depth > rr_depth``, with survival probability
``min(T * eta**2 * alpha_max**k, 0.95)`` where ``T`` is the albedo-free throughput and ``alpha_max``
the largest albedo of the grid: the same for every record of the set and independent of the
reflector colour, and compensated by ``1/q``, so every record stays unbiased.

Lanes and paths: Dr.Jit's LLVM backend runs a loop for a SIMD packet of 8 or 16 lanes until its last
lane is done, and path lengths in the slab are broad (at mu t = 30 the longest of 16 paths has 6 times
the events of the mean one). On the CPU a pass therefore runs fewer lanes than paths
(:data:`PATHS_PER_LANE`): a lane whose path ends leaves the path's outputs at the path's index and
starts the next path of the pass (an atomic counter), so a packet idles only at the pass's end. This
traces the paths 2 to 3 times faster and changes no path: each path's random numbers are the PCG32
stream that Mitsuba's independent sampler gives its lane of that index (seeded from the pass seed and
the path's index), whichever lane traces it.

Determinism: each path's random numbers depend only on the pass seed and the path's index; reflector
hits are appended to a shared buffer in whatever order the threads run, then sorted canonically in
NumPy, and all sums are formed in NumPy in float64. A path set's bytes therefore do not depend on
the thread count or on the lanes that traced it. Paths with a non-finite weight or hit position are
counted and dropped, like the NaN samples of :mod:`stepedge.render.volpath`.

The standard error comes from batch means: a set is traced in ``render.passes`` independent passes
of ``render.paths_per_set / render.passes`` paths, each with its own seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from stepedge.config import RenderSettings, Setup
from stepedge.medium import Medium
from stepedge.render import microfacet
from stepedge.render.accumulation import PathSet, accumulate
from stepedge.render.derivatives import ALBEDO_PARAMETERS, SetupDerivatives
from stepedge.render.mc_error import pass_statistics
from stepedge.render.scene import interface_bsdf, light_dict, medium_dict, reflector_bsdf, select_variant
from stepedge.render.setup import Interface, stack_interfaces, white_reference
from stepedge.seeds import pass_seed

#: Paths per lane of a pass on the CPU (:meth:`FastTracer._lanes`): a lane whose path ends starts the next.
PATHS_PER_LANE = 32

__all__ = ["FastPathError", "PathSet", "SetResult", "FastTracer", "FastRenderer", "accumulate", "events_per_path"]


#: The interfaces a tracer's stack has for a sample thickness (mm), bottom to top
Stack = Callable[[Setup, float], tuple[Interface, ...]]


def events_per_path(mu_t: float, max_depth: int) -> float:
    """Mean events (scatterings plus surface interactions) of one path for optical thickness mu*t: a
    fit to measurements, g in 0-0.8. Sizes jobs and weighs their ETA."""
    return min(float(max_depth), 10.0 + 8.0 * mu_t + 0.05 * mu_t**2)


class FastPathError(ValueError):
    """The fast renderer cannot handle this configuration."""


@dataclass(frozen=True)
class SetResult:
    """Records of one path set: mean and stderr (alpha, channel, pixel) as reflectance factors, and the
    covariance of their error along ``[1, s]`` (alpha, channel, 3; :mod:`stepedge.render.mc_error`)."""

    mean: np.ndarray
    stderr: np.ndarray
    error_cov: np.ndarray
    paths: int
    nan_paths: int
    derivatives: np.ndarray | None = None
    derivatives_stderr: np.ndarray | None = None


def _grey(mi: Any, value: Any) -> Any:
    """First channel of a spectrum (the interfaces, medium and light are grey), or the value itself."""
    return value.x if isinstance(value, mi.Color3f) else value


class _PathState(NamedTuple):
    """The loop state of the tracer: one entry per lane (the path it traces), each a Dr.Jit array over the
    lanes."""

    active: Any  # Bool: the path goes on
    p: Any  # Point3f: position (mm), on a plane after a surface interaction
    d: Any  # Vector3f: direction of travel
    layer: Any  # UInt32: the layer the lane is in (r between planes r - 1 and r; n_planes: the air above)
    depth: Any  # UInt32: events so far (medium scatterings and surface interactions, as stock volpath)
    k: Any  # UInt32: scattering events (the exponent of the albedo, factored out of the path)
    thr: Any  # Float: albedo-free throughput, 1/q of Russian roulette included
    eta: Any  # Float: product of the relative IORs crossed (radiance scaling of Russian roulette)
    weight: Any  # Float: the throughput at escape (0 until the path escapes)
    esc_d: Any  # Vector3f: the direction of escape (for the emitter, evaluated after the loop)
    pid: Any  # UInt32: the path the lane traces (its random numbers and its outputs)
    rng: Any  # mi.PCG32: the path's random numbers (the stream of Mitsuba's independent sampler for the path)


@dataclass(frozen=True)
class _BaseHits:
    """The reflector base's hits of one pass: a shared buffer appended to in any order (sorted in NumPy)."""

    count: Any  # UInt32 (1,): hits so far, also those beyond the buffer (the pass is then rerun)
    x_mm: Any  # Float (capacity,): lateral position of each hit
    lane: Any  # UInt32 (capacity,): the path of each hit
    capacity: Any  # opaque UInt32: the buffers' length

    def record(self, dr: Any, mi: Any, is_base: Any, x_mm: Any, pid: Any) -> None:
        """Append the lateral position of every lane in ``is_base`` (a base hit: its albedo is factored out)
        and the lane's path ``pid``."""
        slot = dr.scatter_inc(self.count, mi.UInt32(0), is_base)
        dr.scatter(self.x_mm, x_mm, slot, is_base & (slot < self.capacity))
        dr.scatter(self.lane, pid, slot, is_base & (slot < self.capacity))


@dataclass(frozen=True)
class _PathOutputs:
    """What a pass's paths leave, indexed by path, written when a path ends; and the next path to start."""

    weight: Any  # Float (n,): the throughput at escape (0: the path did not escape)
    k: Any  # UInt32 (n,): scattering events
    esc_d: Any  # Vector3f (n,): the direction of escape
    next_path: Any  # UInt32 (1,): paths started after the first ``lanes`` (a lane whose path ends takes the next)
    lanes: Any  # opaque UInt32: the lanes, which start the paths 0 .. lanes - 1
    n_paths: Any  # opaque UInt32: the paths of the pass


@dataclass(frozen=True)
class _LoopInputs:
    """What the tracer's loop reads besides its state: what changes between passes is opaque (one kernel per
    job), the rest is the same in every pass."""

    log_alpha_max: Any  # opaque Float: log of the grid's largest albedo (Russian roulette's bound)
    hits: _BaseHits
    phase: Any  # the medium's HG phase function
    channel: Any  # UInt32 0: the medium is grey
    frame: Any  # Frame3f: every plane's frame (normal +z)
    seed: Any  # opaque UInt32: the pass's seed (each path's random numbers derive from it and the path)
    z_top: Any  # Float: the height of the top plane (a path starts 1 mm above it)
    out: _PathOutputs


class FastTracer:
    """Loads the plugins of the virtual setup once (reflector base albedo 1) and traces path sets for
    any (t, g, mu) through the analytic layer stack."""

    def __init__(self, setup: Setup, settings: RenderSettings, *, stack: Stack = stack_interfaces) -> None:
        import mitsuba as mi

        self.setup = setup
        self.stack = stack
        self.settings = settings
        self.variant = select_variant(settings.variant)
        if self.variant == "scalar_rgb":
            raise FastPathError("the fast renderer needs a vectorised Mitsuba variant (llvm_ad_rgb or cuda_ad_rgb)")
        import drjit as dr

        if self.variant.startswith("llvm"):
            dr.set_thread_count(settings.threads)
        self._mi, self._dr = mi, dr
        interfaces = stack(setup, 1.0)
        # plane 0 is the reflector's base (albedo 1: it is factored out), planes 1.. the interfaces;
        # layer r lies between planes r - 1 and r, layer n_planes is the air above the stack
        self._bsdfs = [mi.load_dict(reflector_bsdf(setup, (1.0, 1.0, 1.0)))]
        walk = [itf.walk for itf in interfaces]
        shared = None
        if any(walk):
            # one walk instance for every energy-conserving rough plane, its parameters per plane
            first = interfaces[walk.index(True)]
            shared = microfacet.plane_table(
                mi.load_dict(interface_bsdf(first)),
                [0.0] + [itf.roughness for itf in interfaces],
                [1.0] + [itf.ior_below / itf.ior_above for itf in interfaces],
            )
        self._shared_walk = shared is not None
        self._bsdfs += [shared if w else mi.load_dict(interface_bsdf(itf)) for w, itf in zip(walk, interfaces)]
        self._bsdf_ptrs = mi.BSDFPtr(self._bsdfs)
        self.n_planes = len(self._bsdfs)
        names = [i.name for i in interfaces]
        # a stack without the sample (the bare print in air) has no layer with a medium
        self.sample_layer = 1 + names.index("sample_gel") if "sample_gel" in names else self.n_planes + 1
        self.medium = mi.load_dict(medium_dict(Medium(mu_per_mm=1.0, alpha=1.0, g=0.0)))
        self._medium_params = mi.traverse(self.medium)
        self.emitter = mi.load_dict(light_dict(setup))
        self.white = white_reference(setup)
        self._z = None
        self._hits_per_lane = 4.0

    def update(self, *, t_mm: float, g: float, mu_per_mm: float) -> None:
        """Set the slab's thickness and medium (albedo 1: it is factored out of the paths); all three
        enter the kernel as opaque values."""
        mi, dr = self._mi, self._dr
        z = [0.0] + [itf.z_mm for itf in self.stack(self.setup, t_mm)]
        self._z = mi.Float(z)
        dr.make_opaque(self._z)
        self._medium_params["sigma_t.value.value"] = dr.opaque(mi.Float, float(mu_per_mm))
        self._medium_params["albedo.value.value"] = dr.opaque(mi.Float, 1.0)
        self._medium_params["phase_function.g"] = dr.opaque(mi.Float, float(g))
        self._medium_params.update()

    def _lanes(self, n: int) -> int:
        """The lanes that trace a pass of ``n`` paths: on the CPU a lane whose path ends starts the next one
        (:data:`PATHS_PER_LANE` paths per lane, at least 256 lanes per thread), so that a SIMD packet does not
        wait for its longest path."""
        if not self.variant.startswith("llvm"):
            return n
        return min(n, max(-(-n // PATHS_PER_LANE), 256 * int(self.settings.threads)))

    def _new_path(self, pid: Any, seed: Any, z_top: Any) -> tuple[Any, Any]:
        """The start of path ``pid``: its random numbers (PCG32 seeded as Mitsuba's independent sampler seeds
        its lane ``pid``: the Tiny Encryption Algorithm of the seed and the index) and its position, 1 mm above
        the top plane at a random height within the record."""
        mi = self._mi
        v0, v1 = mi.sample_tea_32(seed, pid)
        rng = mi.PCG32()
        rng.seed(mi.UInt64(v0), mi.UInt64(v1))
        y = (rng.next_float32() - 0.5) * self.setup.record.height_mm
        return mi.Point3f(0.0, y, z_top + 1.0), rng

    def _trace_dr(self, seed: int, n: int, cap: int, alpha_max: float) -> tuple[Any, ...]:
        """One pass of ``n`` paths: each path's escape weight (emitter included) and scattering count, and
        the base hits (count, lateral offsets, paths) in buffers of ``cap`` entries. A path's random numbers
        depend only on the seed and the path's index, never on the lane that traces it."""
        mi, dr = self._mi, self._dr
        lanes = self._lanes(n)
        seed_o = dr.opaque(mi.UInt32, seed)
        cap_o = dr.opaque(mi.UInt32, cap)
        log_alpha_max = dr.opaque(mi.Float, math.log(alpha_max) if alpha_max > 0 else -1e30)
        pid = dr.arange(mi.UInt32, lanes)
        z_top = dr.gather(mi.Float, self._z, mi.UInt32(self.n_planes - 1))
        p0, rng = self._new_path(pid, seed_o, z_top)
        hits = _BaseHits(
            count=dr.zeros(mi.UInt32, 1),
            x_mm=dr.zeros(mi.Float, cap),
            lane=dr.zeros(mi.UInt32, cap),
            capacity=cap_o,
        )
        out = _PathOutputs(
            weight=dr.zeros(mi.Float, n),
            k=dr.zeros(mi.UInt32, n),
            esc_d=dr.zeros(mi.Vector3f, n),
            next_path=dr.zeros(mi.UInt32, 1),
            lanes=dr.opaque(mi.UInt32, lanes),
            n_paths=dr.opaque(mi.UInt32, n),
        )
        # created before the loop (in this order), as the kernel's other inputs
        phase = self.medium.phase_function()
        channel = mi.UInt32(0)
        frame = mi.Frame3f(mi.Vector3f(1.0, 0.0, 0.0), mi.Vector3f(0.0, 1.0, 0.0), mi.Vector3f(0.0, 0.0, 1.0))
        loop = _LoopInputs(
            log_alpha_max=log_alpha_max,
            hits=hits,
            phase=phase,
            channel=channel,
            frame=frame,
            seed=seed_o,
            z_top=z_top,
            out=out,
        )
        start = _PathState(
            active=mi.Bool(True),
            p=p0,
            d=mi.Vector3f(0.0, 0.0, -1.0),
            layer=mi.UInt32(self.n_planes),
            depth=mi.UInt32(0),
            k=mi.UInt32(0),
            thr=mi.Float(1.0),
            eta=mi.Float(1.0),
            weight=mi.Float(0.0),
            esc_d=mi.Vector3f(0.0, 0.0, 1.0),
            pid=pid,
            rng=rng,
        )
        dr.while_loop(
            tuple(start),
            lambda active, *_: active,
            lambda *state: tuple(self._next_path(loop, state[0], self._step(loop, _PathState(*state)))),
            labels=_PathState._fields,
            label="stepedge_fastpath",
        )
        # the light's radiance for each escaping direction (ring envmap or constant environment)
        esc = out.weight != 0
        si_env = dr.zeros(mi.SurfaceInteraction3f, n)
        si_env.wi = -out.esc_d
        weight = dr.select(esc, out.weight * _grey(mi, self.emitter.eval(si_env, esc)), 0.0)
        dr.eval(weight, out.k, hits.count, hits.x_mm, hits.lane)
        return weight, out.k, hits.count, hits.x_mm, hits.lane

    def _next_path(self, loop: _LoopInputs, started: Any, path: _PathState) -> _PathState:
        """A lane whose path ended in this step (active before it, ``started``) leaves the path's outputs at
        its index and starts the next path of the pass, if any is left."""
        mi, dr = self._mi, self._dr
        out = loop.out
        ended = started & ~path.active
        dr.scatter(out.weight, path.weight, path.pid, ended)
        dr.scatter(out.k, path.k, path.pid, ended)
        dr.scatter(out.esc_d, path.esc_d, path.pid, ended)
        new = dr.scatter_inc(out.next_path, mi.UInt32(0), ended) + out.lanes
        fresh = ended & (new < out.n_paths)
        p0, rng0 = self._new_path(new, loop.seed, loop.z_top)
        rng = path.rng
        rng.state = dr.select(fresh, rng0.state, rng.state)
        rng.inc = dr.select(fresh, rng0.inc, rng.inc)
        return _PathState(
            active=path.active | fresh,
            p=dr.select(fresh, p0, path.p),
            d=dr.select(fresh, mi.Vector3f(0.0, 0.0, -1.0), path.d),
            layer=dr.select(fresh, self.n_planes, path.layer),
            depth=dr.select(fresh, 0, path.depth),
            k=dr.select(fresh, 0, path.k),
            thr=dr.select(fresh, 1.0, path.thr),
            eta=dr.select(fresh, 1.0, path.eta),
            weight=dr.select(fresh, 0.0, path.weight),
            esc_d=dr.select(fresh, mi.Vector3f(0.0, 0.0, 1.0), path.esc_d),
            pid=dr.select(fresh, new, path.pid),
            rng=rng,
        )

    def _step(self, loop: _LoopInputs, path: _PathState) -> _PathState:
        """One event of every active lane: Russian roulette, the free flight to a scattering in the slab or
        to the next plane, then the phase function's or the plane's BSDF's new direction, or the escape."""
        mi, dr = self._mi, self._dr
        max_depth, rr_depth = int(self.settings.max_depth), int(self.settings.rr_depth)
        ext = float(self.setup.lateral_extent_mm)
        active, p, d, layer, depth, k, thr, eta, weight, esc_d, pid, rng = path

        def next_1d(mask: Any) -> Any:
            return rng.next_float32(mask)

        def next_2d(mask: Any) -> Any:
            u = rng.next_float32(mask)
            return mi.Point2f(u, rng.next_float32(mask))

        if rr_depth < max_depth:
            q = dr.minimum(thr * dr.square(eta) * dr.exp(loop.log_alpha_max * mi.Float(k)), 0.95)
            rr = active & (depth > rr_depth)
            survive = next_1d(rr) < q
            active &= survive | ~rr
            thr = dr.select(rr & survive, thr / q, thr)
        # the next plane: the one below the lane's layer when it goes down, above when it goes up
        plane = dr.select(d.z < 0, layer - 1, layer)
        has_plane = active & (plane < self.n_planes) & (d.z != 0)
        zp = dr.gather(mi.Float, self._z, plane, has_plane)
        tp = dr.select(has_plane, (zp - p.z) / d.z, dr.inf)
        tp = dr.maximum(tp, 0.0)
        ph = dr.fma(d, tp, p)
        hit = has_plane & (dr.abs(ph.x) <= ext) & (dr.abs(ph.y) <= ext)
        tp = dr.select(hit, tp, dr.inf)
        # free flight in the slab; a surface interaction elsewhere (or when the flight reaches a plane)
        act_m = active & (layer == self.sample_layer)
        mei = self.medium.sample_interaction(mi.Ray3f(p, d), next_1d(act_m), loop.channel, act_m)
        scatter = act_m & mei.is_valid() & (mei.t < tp)
        surface = active & ~scatter
        # scattering event in the slab: albedo factored out (k counts them), HG phase sampling
        depth = dr.select(scatter, depth + 1, depth)
        k = dr.select(scatter, k + 1, k)
        scatter &= depth < max_depth
        ctx = mi.PhaseFunctionContext(None)  # HG samples from the numbers it is given
        wo, pw, ppdf = loop.phase.sample(ctx, mei, next_1d(scatter), next_2d(scatter), scatter)
        thr = dr.select(scatter, thr * _grey(mi, pw), thr)
        # escape: keep the throughput and direction; the emitter is evaluated after the loop
        escaped = surface & ~hit
        weight = dr.select(escaped, thr, weight)
        esc_d = dr.select(escaped, d, esc_d)
        surface &= hit
        # the plane's BSDF, in the plane's frame (normal +z)
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.p = mi.Point3f(ph.x, ph.y, zp)
        si.t = tp
        si.n = loop.frame.n
        si.sh_frame = loop.frame
        si.wi = -d
        if self._shared_walk:
            si.prim_index = plane  # the shared walk's plane (microfacet.plane_table)
        bsdf = dr.gather(mi.BSDFPtr, self._bsdf_ptrs, plane, surface)
        # a base hit: record the lateral position (albedo factored out)
        loop.hits.record(dr, mi, surface & (plane == 0), ph.x, pid)
        bs, bw = bsdf.sample(mi.BSDFContext(), si, next_1d(surface), next_2d(surface), surface)
        thr = dr.select(surface, thr * _grey(mi, bw), thr)
        eta = dr.select(surface, eta * bs.eta, eta)
        depth = dr.select(surface, depth + 1, depth)
        # reflection stays in the layer, transmission crosses the plane
        layer = dr.select(surface, dr.select(bs.wo.z > 0, plane + 1, plane), layer)
        p = dr.select(scatter, mei.p, dr.select(surface, si.p, p))
        d = dr.select(scatter, wo, dr.select(surface, bs.wo, d))
        # a path ends when it escapes, is absorbed (roulette, a failed walk) or reaches max_depth
        active = (scatter | surface) & (thr != 0) & (depth < max_depth)
        return _PathState(active, p, d, layer, depth, k, thr, eta, weight, esc_d, pid, rng)

    def trace(self, seed: int, n: int, alpha_max: float = 1.0) -> PathSet:
        """Trace ``n`` paths with the given seed for the current (t, g, mu) (see :meth:`update`)."""
        if self._z is None:
            raise RuntimeError("call update() first")
        cap = max(1024, int(n * self._hits_per_lane * 1.25))
        while True:
            weight, k, counter, buf_x, buf_lane = self._trace_dr(seed, n, cap, alpha_max)
            total = int(np.asarray(counter)[0])
            if total <= cap:
                break
            cap = int(total * 1.1) + 1024  # the trace is deterministic: rerun with room for every hit
        self._hits_per_lane = max(0.5, total / n)
        w = np.asarray(weight).astype(np.float64) / self.white
        kk = np.asarray(k).astype(np.int64)
        hx = np.asarray(buf_x)[:total].astype(np.float64)
        hl = np.asarray(buf_lane)[:total].astype(np.int64)
        bad = ~np.isfinite(w)
        bad_hits = ~np.isfinite(hx)
        if bad_hits.any():
            bad[hl[bad_hits]] = True
        nan_paths = int(bad.sum())
        w[bad] = 0.0
        keep = w[hl] != 0.0  # hits of paths that never contribute are not needed
        hx, hl = hx[keep], hl[keep]
        order = np.lexsort((hx, hl))
        return PathSet(weight=w, k=kk, hit_path=hl[order], hit_x=hx[order], n_paths=n - nan_paths, nan_paths=nan_paths)


def _pass_mean(per_pass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mean over the passes (axis 0) and its standard error (NaN from one pass)."""
    n = per_pass.shape[0]
    mean = per_pass.mean(axis=0)
    se = per_pass.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.full_like(mean, np.nan)
    return mean, se


class FastRenderer:
    """Renders whole alpha axes of records for (t, g, mu) path sets, in ``render.passes`` batches.

    ``derivatives`` names the setup parameters whose record derivatives each set also yields
    (alpha, parameter, channel, pixel), every one from the same pass seeds as the records (common
    random numbers, :mod:`stepedge.render.derivatives`): the reflector albedos' exactly from the
    records' own paths (:func:`accumulate`'s ``albedo_derivatives``) in every pass; a geometric one's from
    two more traces per pass, at the parameter moved by +-step, in the first ``setup.uncertainty``
    ``geometric_passes`` of the passes (the mean and standard error over those). The
    records themselves are what they are without derivatives, byte for byte."""

    def __init__(
        self, setup: Setup, settings: RenderSettings, alphas: Sequence[float], derivatives: Sequence[str] = ()
    ) -> None:
        self.tracer = FastTracer(setup, settings)
        self.setup = setup
        self.settings = settings
        self.alphas = tuple(float(a) for a in alphas)
        self.variant = self.tracer.variant
        self.derivatives = tuple(derivatives)
        self._derivatives = SetupDerivatives(setup, settings, self.derivatives, FastTracer)

    def _accumulate(self, ps: PathSet) -> np.ndarray:
        """The records of ``ps`` at the setup's albedos."""
        rec, refl = self.setup.record, self.setup.reflector
        return accumulate(ps, self.alphas, refl.black_albedo, refl.white_albedo, rec.pixels, rec.width_mm)

    def render_set(self, *, t_mm: float, g: float, mu_per_mm: float, seed: int) -> SetResult:
        """The records of one path set: every alpha of the renderer's axis at (t_mm, g, mu_per_mm), with
        their derivatives (``derivatives``: the mean over the passes, and its standard error)."""
        s = self.settings
        passes = int(s.passes)
        per_pass = int(s.paths_per_set) // passes
        self.tracer.update(t_mm=t_mm, g=g, mu_per_mm=mu_per_mm)
        rec = self.setup.record
        refl = self.setup.reflector
        means = []
        derivs, albedo_derivs = [], []
        geometric_passes = self.setup.uncertainty.geometric_passes(passes)
        albedo_index = [i for i, name in enumerate(self.derivatives) if name in ALBEDO_PARAMETERS]
        paths = nan_paths = 0
        for p in range(passes):
            ps = self.tracer.trace(pass_seed(seed, p), per_pass, max(self.alphas))
            if self.derivatives:
                mean, d_white, d_black = accumulate(
                    ps, self.alphas, refl.black_albedo, refl.white_albedo, rec.pixels, rec.width_mm, True
                )
                means.append(mean)
                albedo = {"reflector_white": d_white, "reflector_black": d_black}
                if p < geometric_passes:
                    derivs.append(
                        self._derivatives.of_pass(
                            self.tracer,
                            self._accumulate,
                            mean,
                            albedo,
                            (pass_seed(seed, p), per_pass, max(self.alphas)),
                            (t_mm, g, mu_per_mm),
                        )
                    )
                if albedo_index:
                    albedo_derivs.append(np.stack([albedo[self.derivatives[i]] for i in albedo_index], axis=1))
            else:
                means.append(
                    accumulate(ps, self.alphas, refl.black_albedo, refl.white_albedo, rec.pixels, rec.width_mm)
                )
            paths += ps.n_paths
            nan_paths += ps.nan_paths
        m = np.stack(means)
        mean, stderr, error_cov = pass_statistics(m)
        d = d_se = None
        if derivs:
            d, d_se = _pass_mean(np.stack(derivs))
            if albedo_index:  # the albedos' from every pass
                d[:, albedo_index], d_se[:, albedo_index] = _pass_mean(np.stack(albedo_derivs))
        return SetResult(
            mean=mean,
            stderr=stderr,
            error_cov=error_cov,
            paths=paths,
            nan_paths=nan_paths,
            derivatives=d,
            derivatives_stderr=d_se,
        )
