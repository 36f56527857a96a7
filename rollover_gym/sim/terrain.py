"""Terrain: a (possibly tilted) asphalt plane or a seeded field heightfield.

Each terrain is both a PyBullet body (what the tyre rays and the body collisions hit) and
an analytic height function ``height_m(x, y)`` with its gradient (what the ground truth
uses for "roll relative to the terrain" and what the driver and plots use). For the field,
PyBullet gets the same function sampled on a grid, so the two agree to the triangulation
error (< 2 % of the bump amplitude for wavelengths >= 10 grid cells).

Conventions: ``slope_pct`` > 0 means the ground rises towards +x (uphill when driving
along +x); ``cross_slope_pct`` > 0 means it rises towards +y (the left side is higher).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import ParameterError, check_range, surface
from .features import TerrainFeature, feature_height_and_gradient, features_at, pack_features
from .patches import check_patches, surface_index_at

TERRAIN_KINDS = ("plane", "field")


@dataclass(frozen=True)
class TerrainConfig:
    """Terrain description (all lengths in m, slopes in %).

    ======================  =====  ==========================================================
    field                   unit   meaning
    ======================  =====  ==========================================================
    kind                    -      ``"plane"`` (asphalt track, tilt table) or ``"field"``
    surface                 -      ``asphalt``, ``natural_soil``, ``dry_grass``, ``wet_grass``
    slope_pct               %      grade along x (rises towards +x)
    cross_slope_pct         %      grade along y (rises towards +y)
    bump_amplitude_m        m      field only: amplitude of the random bumps
    bump_wavelength_m       m      field only: mean wavelength of the bumps
    size_m                  m      field only: side of the square field, centred on origin
    resolution_m            m      field only: grid spacing of the heightfield
    seed                    -      field only: seed of the bump generator
    features                -      field only: single features at a position, a tuple of
                                   :class:`~rollover_gym.sim.features.TerrainFeature` or
                                   of mappings (bump, ridge, ditch, kerb, incline;
                                   issue 16.5)
    patches                 -      strips of another surface under the tyres, a tuple of
                                   :class:`~rollover_gym.sim.patches.SurfacePatch` or of
                                   mappings (surface, x_m, y_m, length_m, width_m,
                                   heading_deg); any kind; at most 63
    ======================  =====  ==========================================================
    """

    kind: str = "plane"
    surface: str = "asphalt"
    slope_pct: float = 0.0
    cross_slope_pct: float = 0.0
    bump_amplitude_m: float = 0.0
    bump_wavelength_m: float = 8.0
    size_m: float = 200.0
    resolution_m: float = 0.5
    seed: int = 0
    features: tuple = ()
    patches: tuple = ()

    def __post_init__(self) -> None:
        if self.kind not in TERRAIN_KINDS:
            raise ParameterError(f"terrain.kind = {self.kind!r} is unknown; allowed: "
                                 f"{list(TERRAIN_KINDS)}")
        try:
            surface(self.surface)
        except ParameterError as e:
            raise ParameterError(f"terrain.{e}") from None
        check_range("terrain.slope_pct", self.slope_pct, -100.0, 100.0)
        check_range("terrain.cross_slope_pct", self.cross_slope_pct, -100.0, 100.0)
        check_range("terrain.bump_amplitude_m", self.bump_amplitude_m, 0.0, 1.0)
        check_range("terrain.bump_wavelength_m", self.bump_wavelength_m, 1.0, 200.0)
        check_range("terrain.size_m", self.size_m, 20.0, 1000.0)
        check_range("terrain.resolution_m", self.resolution_m, 0.1, 2.0)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ParameterError(f"terrain.seed = {self.seed!r} must be an integer >= 0")
        if self.kind == "field" and self.size_m / self.resolution_m > 2000:
            raise ParameterError("terrain.size_m / terrain.resolution_m must be <= 2000 "
                                 f"(got {self.size_m / self.resolution_m:g})")
        if self.kind == "plane" and self.bump_amplitude_m > 0:
            raise ParameterError("terrain.bump_amplitude_m must be 0 for kind='plane' "
                                 "(bumps need kind='field')")
        self._check_features()
        object.__setattr__(self, "patches", check_patches(self.patches))

    def _check_features(self) -> None:
        """Features as a tuple of TerrainFeature (mappings converted), each at least two
        heightfield cells wide, on a field only."""
        specs = self.features
        if not isinstance(specs, (list, tuple)):
            raise ParameterError(f"terrain.features must be a list, got {type(specs).__name__}")
        try:
            feats = tuple(TerrainFeature.from_spec(f, i) for i, f in enumerate(specs))
        except ParameterError as e:
            raise ParameterError(f"terrain.{e}") from None
        object.__setattr__(self, "features", feats)
        if feats and self.kind != "field":
            raise ParameterError("terrain.features need kind='field' (a heightfield)")
        for i, f in enumerate(feats):
            if f.width_m < 2.0 * self.resolution_m:
                raise ParameterError(
                    f"terrain.features[{i}].width_m = {f.width_m:g} must be at least two "
                    f"heightfield cells (2 x terrain.resolution_m = "
                    f"{2 * self.resolution_m:g} m)")


N_BUMP_WAVES = 12
# the height range [m] of an enveloped heightfield (SimConfig.heightfield = "replace"): +/- a
# 1 km field at 100 % in both directions; float32 heights keep ~0.1 mm up there
HEIGHTFIELD_ENVELOPE_M = 1024.0


class Terrain:
    """Analytic terrain z = s_x x + s_y y + bumps(x, y), and its PyBullet body."""

    def __init__(self, cfg: TerrainConfig):
        self.cfg = cfg
        self.surface = surface(cfg.surface)
        self.sx = cfg.slope_pct / 100.0
        self.sy = cfg.cross_slope_pct / 100.0
        # Bumps: a sum of plane waves with random directions, wavelengths (+/-30 %) and
        # phases, scaled so their standard deviation equals that of one sinusoid of the
        # given amplitude (a / sqrt 2). Seeded: same seed, same field.
        rng = np.random.default_rng(cfg.seed)
        k = N_BUMP_WAVES
        ang = rng.uniform(0, 2 * math.pi, k)
        lam = cfg.bump_wavelength_m * rng.uniform(0.7, 1.3, k)
        self._kx = 2 * math.pi / lam * np.cos(ang)
        self._ky = 2 * math.pi / lam * np.sin(ang)
        self._ph = rng.uniform(0, 2 * math.pi, k)
        self._amp = cfg.bump_amplitude_m * math.sqrt(2.0 / k) if cfg.kind == "field" else 0.0
        self._k = np.vstack([self._kx, self._ky])         # (2, K) wave vectors
        self._waves = list(zip(self._kx.tolist(), self._ky.tolist(), self._ph.tolist()))
        self.features = cfg.features
        self.feature_pack = pack_features(self.features)   # the scalar path's (C) input
        self.patches = cfg.patches
        # the terrain's surface, then each patch's (the tyres index this tuple)
        self.surfaces = (self.surface, *(surface(p.surface) for p in cfg.patches))
        self.body_id: int | None = None
        self._grid: tuple | None = None   # (origin, spacing, n, heights) once built
        self._grid_cache: tuple | None = None     # grid() once computed
        self.shape_id: int | None = None   # an enveloped heightfield's shape (build)

    def surface_at(self, x: float, y: float):
        """The surface (tyre coefficients) at (x, y): a patch's, or the terrain's own."""
        return self.surfaces[surface_index_at(self.patches, x, y)]

    # ---- analytic surface -------------------------------------------------------------
    def height_m(self, x, y):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        z = self.sx * x + self.sy * y
        if self._amp:
            arg = np.multiply.outer(x, self._kx) + np.multiply.outer(y, self._ky) + self._ph
            z = z + self._amp * np.sin(arg).sum(-1)
        if self.features:
            z = z + (features_at(self.features, self.feature_pack, float(x), float(y))[0]
                     if z.ndim == 0 else feature_height_and_gradient(self.features, x, y)[0])
        return z

    def gradient(self, x, y):
        """(dz/dx, dz/dy) of the analytic surface."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        gx = np.full(np.shape(x), self.sx)
        gy = np.full(np.shape(y), self.sy)
        if self._amp:
            arg = np.multiply.outer(x, self._kx) + np.multiply.outer(y, self._ky) + self._ph
            c = np.cos(arg)
            gx = gx + self._amp * (c * self._kx).sum(-1)
            gy = gy + self._amp * (c * self._ky).sum(-1)
        if self.features:
            _, fx, fy = feature_height_and_gradient(self.features, x, y)
            gx, gy = gx + fx, gy + fy
        return gx, gy

    def normal(self, x: float, y: float) -> tuple[float, float, float]:
        """Unit normal (-dz/dx, -dz/dy, 1)/norm of the analytic surface at (x, y).

        Scalar Python (it runs for every wheel at every physics step on a field).
        """
        gx, gy = self.sx, self.sy
        if self._amp:
            a = self._amp
            for kx, ky, ph in self._waves:
                c = a * math.cos(kx * x + ky * y + ph)
                gx += c * kx
                gy += c * ky
        if self.features:
            _, fx, fy = features_at(self.features, self.feature_pack, x, y)
            gx, gy = gx + fx, gy + fy
        inv = 1.0 / math.sqrt(gx * gx + gy * gy + 1.0)
        return (-gx * inv, -gy * inv, inv)

    def height_fast_m(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height by bilinear interpolation of the heightfield grid (field) or exactly (plane).

        Cheaper than :meth:`height_m` for many points; agrees with it at the grid vertices
        and within the triangulation error between them. Outside the grid: clamped edge.
        """
        if self._grid is None:
            return self.sx * x + self.sy * y
        x0, res, n, zz = self._grid
        # (np.maximum / np.minimum: np.clip's values without its ~4 us of dispatch; the
        # grid read through one flat index, zz[i, j] = flat[i n + j])
        hi = n - 1.000001
        fx = np.minimum(np.maximum((x - x0) / res, 0.0), hi)
        fy = np.minimum(np.maximum((y - x0) / res, 0.0), hi)
        i, j = fx.astype(int), fy.astype(int)
        u, v = fx - i, fy - j
        flat, k = self._grid_flat, i * n + j
        return ((1 - u) * (1 - v) * flat[k] + u * (1 - v) * flat[k + n]
                + (1 - u) * v * flat[k + 1] + u * v * flat[k + n + 1])

    def heightfield(self) -> tuple[float, float, int, np.ndarray] | None:
        """(origin x = y [m], spacing [m], n, the n * n heights flat, [i n + j] with i along
        x) of the grid :meth:`height_fast_m` interpolates; None for a plane (no grid)."""
        if self._grid is None:
            return None
        x0, res, n, _ = self._grid
        return x0, res, n, self._grid_flat

    def normals(self, points) -> list[tuple[float, float, float]]:
        """:meth:`normal` at several (x, y, ...) points in one numpy evaluation."""
        xy = np.asarray(points, dtype=float)[:, :2]
        gx = np.full(len(xy), self.sx)
        gy = np.full(len(xy), self.sy)
        if self._amp:
            c = self._amp * np.cos(xy @ self._k + self._ph)
            gx = gx + c @ self._kx
            gy = gy + c @ self._ky
        if self.features:
            _, fx, fy = feature_height_and_gradient(self.features, xy[:, 0], xy[:, 1])
            gx, gy = gx + fx, gy + fy
        inv = 1.0 / np.sqrt(gx * gx + gy * gy + 1.0)
        return list(zip((-gx * inv).tolist(), (-gy * inv).tolist(), inv.tolist()))

    # ---- PyBullet body ----------------------------------------------------------------
    def grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid coordinates and heights (rows along x, columns along y)."""
        n = int(round(self.cfg.size_m / self.cfg.resolution_m)) + 1
        half = 0.5 * (n - 1) * self.cfg.resolution_m
        xs = np.linspace(-half, half, n)
        ys = np.linspace(-half, half, n)
        zz = self.height_m(xs[:, None], ys[None, :])
        return xs, ys, zz

    def fits_envelope(self) -> bool:
        """A field whose heights lie inside :data:`HEIGHTFIELD_ENVELOPE_M` (the condition of
        :meth:`build`'s ``envelope`` and of :meth:`replace_heights`)."""
        if self.cfg.kind != "field":
            return False
        zz = self._grid_heights()[2]
        return float(np.max(np.abs(zz))) < HEIGHTFIELD_ENVELOPE_M

    def _grid_heights(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._grid_cache is None:
            self._grid_cache = self.grid()
        return self._grid_cache

    def _enveloped_data(self) -> list[float]:
        """The heights in PyBullet's order [i + j numRows] with a ring of one cell (one
        resolution) around the field at -:data:`HEIGHTFIELD_ENVELOPE_M`, one corner of it at
        +: every enveloped field has the same height range, so PyBullet's shape (its local
        origin and bounds are fixed by the range at its creation) is the same whether built
        fresh or replaced. Beyond the field's edge the ground falls away as a cliff, as
        good as none (a boom-height ray 5 cm past the edge would meet it ~100 m down); the
        machine itself is stopped 1.5 m inside the edge (``left_field``)."""
        zz = np.pad(self._grid_heights()[2], 1, constant_values=-HEIGHTFIELD_ENVELOPE_M)
        zz[0, 0] = HEIGHTFIELD_ENVELOPE_M
        return zz.T.reshape(-1).tolist()

    def replace_heights(self, client, old: "Terrain") -> bool:
        """This field's heights written into ``old``'s enveloped heightfield (built by
        :meth:`build` with ``envelope=True``) in place: ~0.1 s where a fresh build takes
        ~0.45 s (240 m at 0.5 m); this terrain then owns that shape and body. False
        (nothing changed) when ``old`` has no enveloped heightfield, the grid size
        differs or these heights leave the envelope."""
        if old.shape_id is None or old._grid is None or not self.fits_envelope():
            return False
        n_cells = len(self._grid_heights()[0]) + 2
        if old._grid[2] + 2 != n_cells:
            return False
        res = self.cfg.resolution_m
        client.createCollisionShape(
            client.GEOM_HEIGHTFIELD, meshScale=(res, res, 1.0),
            heightfieldData=self._enveloped_data(), numHeightfieldRows=n_cells,
            numHeightfieldColumns=n_cells, replaceHeightfieldIndex=old.shape_id)
        self._keep_grid(old.body_id)
        self.shape_id = old.shape_id
        return True

    def _keep_grid(self, body: int) -> None:
        xs, _, zz = self._grid_heights()
        self._grid = (float(xs[0]), self.cfg.resolution_m, len(xs), zz)
        self._grid_flat = np.ascontiguousarray(zz).reshape(-1)
        self.body_id = body

    def build(self, client, envelope: bool = False) -> int:
        """Create the terrain body in a PyBullet client; returns its body id. ``envelope``
        (a field inside the envelope, :meth:`fits_envelope`): the heightfield of
        :meth:`_enveloped_data`, placed at z = 0, which :meth:`replace_heights` can refill
        with another field's heights; its shape id is ``self.shape_id``."""
        p = client
        self.shape_id = None
        if self.cfg.kind == "plane":
            shape = p.createCollisionShape(p.GEOM_PLANE)
            n = self.normal(0.0, 0.0)
            # rotation taking +z onto the plane normal: axis z x n, angle acos(n_z)
            axis = np.cross([0.0, 0.0, 1.0], n)
            s = np.linalg.norm(axis)
            if s < 1e-12:
                quat = (0.0, 0.0, 0.0, 1.0)
            else:
                a = math.atan2(s, n[2])
                axis = axis / s
                quat = (*(axis * math.sin(a / 2)), math.cos(a / 2))
            body = p.createMultiBody(0, shape, -1, (0, 0, 0), quat)
            p.changeVisualShape(body, -1, rgbaColor=(0.45, 0.45, 0.47, 1))
        elif envelope and self.fits_envelope():
            n = len(self._grid_heights()[0]) + 2
            res = self.cfg.resolution_m
            shape = p.createCollisionShape(
                p.GEOM_HEIGHTFIELD, meshScale=(res, res, 1.0),
                heightfieldData=self._enveloped_data(), numHeightfieldRows=n,
                numHeightfieldColumns=n)
            body = p.createMultiBody(0, shape, -1, (0, 0, 0), (0, 0, 0, 1))
            self.shape_id = shape
        else:
            xs, ys, zz = self._grid_heights()
            n = len(xs)
            res = self.cfg.resolution_m
            # PyBullet's heightfield data is indexed [i + j * numRows] with i along x;
            # the shape is centred on the mid-height (max + min) / 2.
            data = zz.T.reshape(-1)
            shape = p.createCollisionShape(
                p.GEOM_HEIGHTFIELD, meshScale=(res, res, 1.0), heightfieldData=data.tolist(),
                numHeightfieldRows=n, numHeightfieldColumns=n)
            mid = 0.5 * (float(zz.max()) + float(zz.min()))
            body = p.createMultiBody(0, shape, -1, (0, 0, mid), (0, 0, 0, 1))
        if self.cfg.kind == "plane":
            self.body_id = body
        else:
            p.changeVisualShape(body, -1, rgbaColor=(0.42, 0.52, 0.28, 1))
            self._keep_grid(body)
        return body

