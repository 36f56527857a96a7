"""The world the camera sees: a second PyBullet client used only for pictures.

Why a second client: TinyRenderer's cost is the ground (the 240 m field heightfield is
~460 k triangles: 280-350 ms a frame; the robot alone 10-14 ms, measured 2026-12-16), and
anything added to the physics client (a coarse visual mesh, hidden visuals) would be a
change to the simulated world. Here the machine's own URDF is posed each frame like the
simulated one (base pose + every joint position) over the terrain drawn as a coarse
two-tone mesh (checks of ~6 m: the slope and the speed readable), so rendering cannot
change an episode (bit-identical with and without frames, tested) and costs ~90 ms a
480 x 320 frame.
"""

from __future__ import annotations

import numpy as np

FIELD_CELLS = 120                 # mesh cells along each side of the field
CHECK_M = 6.0                     # size of one check of the two-tone ground
PLANE_SIZE_M = 600.0              # extent of the mesh standing for an infinite plane
PLANE_CHECK_M = 10.0              # a plane needs no fine mesh: one cell per check
COLOURS = {"field": ((0.33, 0.47, 0.22, 1.0), (0.41, 0.56, 0.28, 1.0)),
           "plane": ((0.40, 0.40, 0.42, 1.0), (0.48, 0.48, 0.50, 1.0))}


def ground_mesh(terrain) -> tuple[np.ndarray, list[list[int]]]:
    """Vertices (N, 3) in world coordinates and the triangle indices of the two tones."""
    cfg = terrain.cfg
    size = float(cfg.size_m) if cfg.kind == "field" else PLANE_SIZE_M
    cells = FIELD_CELLS if cfg.kind == "field" else int(PLANE_SIZE_M / PLANE_CHECK_M)
    xs = np.linspace(-size / 2, size / 2, cells + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    Z = np.asarray(terrain.height_fast_m(X.ravel(), Y.ravel()), dtype=float)
    verts = np.c_[X.ravel(), Y.ravel(), Z]
    per_check = max(1, int(round(CHECK_M / (size / cells)))) if cfg.kind == "field" else 1
    i, j = np.meshgrid(np.arange(cells), np.arange(cells), indexing="ij")
    a = (i * (cells + 1) + j).ravel()
    b, c = a + 1, a + cells + 1
    d = c + 1
    tris = np.c_[a, c, b, b, c, d]                        # counter-clockwise seen from above
    tone = ((i // per_check + j // per_check) % 2).ravel()
    return verts, [tris[tone == k].ravel().tolist() for k in (0, 1)]


class RenderWorld:
    """The picture-only client, rebuilt when the machine's URDF or the terrain changes."""

    def __init__(self):
        self.client = None
        self._key = None
        self.robot = None
        self._ground: list[int] = []
        self._ground_pose0 = self._ground_pose = None
        self._n_joints = 0

    def sync(self, sim):
        """Pose the picture world like ``sim``; returns its client."""
        from ..sim.urdf import machine_urdf_path
        key = (str(machine_urdf_path(sim.mp)), sim.config.terrain)
        if key != self._key:
            self._build(sim, key)
        p, src = self.client, sim.client
        pos, orn = src.getBasePositionAndOrientation(sim.robot)
        p.resetBasePositionAndOrientation(self.robot, pos, orn)
        for j, st in enumerate(src.getJointStates(sim.robot, range(self._n_joints))):
            p.resetJointState(self.robot, j, st[0])
        self._sync_ground(sim)
        return p

    def _build(self, sim, key) -> None:
        import pybullet as pb
        from pybullet_utils.bullet_client import BulletClient

        from ..sim.quiet import quiet_c_output
        if self.client is None:
            with quiet_c_output():
                self.client = BulletClient(connection_mode=pb.DIRECT)
        p = self.client
        p.resetSimulation()
        self.robot = p.loadURDF(key[0], (0, 0, 3), (0, 0, 0, 1))
        self._n_joints = p.getNumJoints(self.robot)
        verts, tones = ground_mesh(sim.terrain)
        self._ground = []
        for idx, rgba in zip(tones, COLOURS[sim.terrain.cfg.kind]):
            if idx:
                vs = p.createVisualShape(pb.GEOM_MESH, vertices=verts.tolist(), indices=idx,
                                         rgbaColor=rgba)
                self._ground.append(p.createMultiBody(0, -1, vs))
        self._ground_pose0 = sim.client.getBasePositionAndOrientation(sim.ground)
        self._ground_pose = self._ground_pose0
        self._key = key

    def _sync_ground(self, sim) -> None:
        """The tilt table moves the physics ground: move the mesh by the same transform."""
        pos, orn = sim.client.getBasePositionAndOrientation(sim.ground)
        if (pos, orn) == self._ground_pose:
            return
        self._ground_pose = (pos, orn)
        p = self.client
        inv_pos, inv_orn = p.invertTransform(*self._ground_pose0)
        rel = p.multiplyTransforms(pos, orn, inv_pos, inv_orn)
        for body in self._ground:
            p.resetBasePositionAndOrientation(body, *rel)

    def close(self) -> None:
        if self.client is not None:
            try:
                self.client.disconnect()
            except Exception:  # already gone (the process is ending)
                pass
            self.client = None
            self._key = None
