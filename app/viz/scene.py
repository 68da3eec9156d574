"""The MuJoCo kitchen as viser scene nodes: one node per visual geom, built once from the MjModel,
posed from MjData as practice runs.

Which geoms are visual: MuJoCo's own viewer draws geom groups 0-2 by default
(`mjvOption.geomgroup` = 1,1,1,0,0,0), and this MJCF follows that convention — group 0 holds the
floor and the Franka's visual meshes, group 1 the kitchen's visual meshes and primitives, group 3
the Franka's collision capsules and group 4 the kitchen's collision meshes. We draw what MuJoCo
draws: groups 0-2 (118 geoms in gymnasium-robotics 1.4.2's `kitchen_env_model.xml`).

Poses come from `data.geom_xpos` / `data.geom_xmat` (world frame), so the scene is flat (no body
hierarchy) and a frame only sends the geoms that moved — the counters and walls never do.
"""
from __future__ import annotations

from collections.abc import Iterable

import mujoco
import numpy as np
import trimesh
import viser
from scipy.spatial.transform import Rotation

VISUAL_GROUPS = (0, 1, 2)
HIGHLIGHT_RGB = (255, 140, 0)  # the commanded goal's target element
GHOST_OPACITY = 0.35
INFINITE_PLANE_HALF_SIZE = 5.0  # MuJoCo draws a size-0 plane as infinite; we draw it this large
_POSE_TOLERANCE = 1e-5  # metres / quaternion units below which a geom counts as not moved
_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)


def visual_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the geoms MuJoCo's viewer draws by default (groups 0-2)."""
    return np.flatnonzero(np.isin(model.geom_group, VISUAL_GROUPS))


def geom_rgba(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    """The colour MuJoCo renders a geom with: its material's rgba when the geom leaves rgba at the
    default (MuJoCo's rule), times the mean colour of the material's texture (viser meshes carry
    no UVs here, so a texture's average stands in for it)."""
    rgba = np.array(model.geom_rgba[geom_id], dtype=np.float32)
    mat = int(model.geom_matid[geom_id])
    if mat < 0 or not np.allclose(rgba, _DEFAULT_GEOM_RGBA):
        return rgba
    rgba = np.array(model.mat_rgba[mat], dtype=np.float32)
    tex = int(model.mat_texid[mat, mujoco.mjtTextureRole.mjTEXROLE_RGB])
    if tex >= 0:
        rgba[:3] *= _texture_mean(model, tex)
    return rgba


def _texture_mean(model: mujoco.MjModel, tex: int) -> np.ndarray:
    n_channel = int(model.tex_nchannel[tex])
    size = int(model.tex_width[tex] * model.tex_height[tex] * n_channel)
    start = int(model.tex_adr[tex])
    pixels = model.tex_data[start:start + size].reshape(-1, n_channel)[:, :3]
    return pixels.mean(axis=0) / 255.0


def world_wxyz(xmat: np.ndarray) -> np.ndarray:
    """(N, 9) row-major rotation matrices (MjData.geom_xmat) -> (N, 4) unit quaternions, w first."""
    return Rotation.from_matrix(xmat.reshape(-1, 3, 3)).as_quat(scalar_first=True)


def _mesh_arrays(model: mujoco.MjModel, mesh_id: int) -> tuple[np.ndarray, np.ndarray]:
    v0, nv = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
    f0, nf = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
    return np.array(model.mesh_vert[v0:v0 + nv]), np.array(model.mesh_face[f0:f0 + nf])


def add_geom(scene: viser.SceneApi, name: str, model: mujoco.MjModel, geom_id: int,
             rgb: tuple[int, int, int], opacity: float | None) -> viser.SceneNodeHandle:
    """One viser node shaped like MuJoCo geom `geom_id`, in the geom's own frame (MuJoCo sizes are
    half-extents; viser boxes and cylinders take full extents). Raises on types the kitchen does
    not use (height fields, SDFs)."""
    kind = int(model.geom_type[geom_id])
    size = model.geom_size[geom_id]
    style = dict(color=rgb, opacity=opacity)
    g = mujoco.mjtGeom
    if kind == g.mjGEOM_MESH:
        vertices, faces = _mesh_arrays(model, int(model.geom_dataid[geom_id]))
        return scene.add_mesh_simple(name, vertices, faces, **style)
    if kind == g.mjGEOM_BOX:
        return scene.add_box(name, dimensions=tuple(2.0 * size), **style)
    if kind == g.mjGEOM_CYLINDER:
        return scene.add_cylinder(name, radius=float(size[0]), height=2.0 * float(size[1]),
                                  radial_segments=24, **style)
    if kind == g.mjGEOM_SPHERE:
        return scene.add_icosphere(name, radius=float(size[0]), subdivisions=2, **style)
    if kind == g.mjGEOM_ELLIPSOID:
        return scene.add_icosphere(name, radius=1.0, scale=tuple(size), subdivisions=2, **style)
    if kind == g.mjGEOM_CAPSULE:
        capsule = trimesh.creation.capsule(height=2.0 * float(size[1]), radius=float(size[0]), count=[12, 12])
        return scene.add_mesh_simple(name, capsule.vertices, capsule.faces, **style)
    if kind == g.mjGEOM_PLANE:
        hx, hy = (float(s) if s > 0 else INFINITE_PLANE_HALF_SIZE for s in size[:2])
        quad = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        return scene.add_mesh_simple(name, quad, np.array([[0, 1, 2], [0, 2, 3]]), side="double",
                                     receive_shadow=0.3, **style)
    raise ValueError(f"geom {geom_id} has type {mujoco.mjtGeom(kind).name}, which the viewer cannot draw")


def subtree_bodies(model: mujoco.MjModel, root: int) -> set[int]:
    """`root` and every body below it in the kinematic tree (what moves when root's joint moves)."""
    bodies = {root}
    for b in range(root + 1, model.nbody):  # MuJoCo orders bodies parents-first
        if int(model.body_parentid[b]) in bodies:
            bodies.add(b)
    return bodies


def element_body(model: mujoco.MjModel, qpos_index: int) -> int:
    """The body moved by the joint whose coordinate sits at `qpos_index`."""
    joints = np.flatnonzero(model.jnt_qposadr == qpos_index)
    if joints.size == 0:
        raise ValueError(f"no joint has qpos address {qpos_index}")
    return int(model.jnt_bodyid[joints[0]])


class KitchenScene:
    """The live kitchen: geom nodes under `root`, updated in place by `update(data)`.

    `element_qpos` maps element names (sim.elements) to their joint's qpos index; the element's
    geoms (its body subtree) are what `highlight` recolours and what the goal ghost shows.
    """

    def __init__(self, scene: viser.SceneApi, model: mujoco.MjModel, element_qpos: dict[str, int],
                 root: str = "/kitchen") -> None:
        self.model, self.root = model, root
        self.geom_ids = visual_geom_ids(model)
        self._scene = scene
        rgba = np.array([geom_rgba(model, int(i)) for i in self.geom_ids])
        self._rgb = [tuple(int(c) for c in np.round(255 * col[:3])) for col in rgba]
        self._opacity = [None if a >= 1.0 else float(a) for a in rgba[:, 3]]
        self.nodes = [add_geom(scene, f"{root}/geom_{int(i)}", model, int(i), rgb, op)
                      for i, rgb, op in zip(self.geom_ids, self._rgb, self._opacity)]
        self._sent_pos = np.full((len(self.geom_ids), 3), np.inf)
        self._sent_wxyz = np.full((len(self.geom_ids), 4), np.inf)
        slot_of_body: dict[int, list[int]] = {}
        for slot, g in enumerate(self.geom_ids):
            slot_of_body.setdefault(int(model.geom_bodyid[g]), []).append(slot)
        self.element_slots: dict[str, list[int]] = {
            name: sorted(s for b in subtree_bodies(model, element_body(model, q)) for s in slot_of_body.get(b, []))
            for name, q in element_qpos.items()}
        self._element_qpos = dict(element_qpos)
        self._highlighted: set[str] = set()
        self._ghost_nodes: list[viser.SceneNodeHandle] = []
        self._ghost_data = mujoco.MjData(model)

    def update(self, data: mujoco.MjData) -> int:
        """Send the positions / orientations that changed since the last call (a sliding door only
        sends positions); returns how many geoms changed.
        Copies MjData's arrays first: a practice thread may be stepping `data` meanwhile, so a frame
        can mix two sim steps (harmless on screen) but never reads a buffer being resized."""
        pos = np.array(data.geom_xpos)[self.geom_ids]
        wxyz = world_wxyz(np.array(data.geom_xmat)[self.geom_ids])
        quat_change = np.minimum(np.abs(wxyz - self._sent_wxyz).max(1), np.abs(wxyz + self._sent_wxyz).max(1))
        moved = np.abs(pos - self._sent_pos).max(1) > _POSE_TOLERANCE
        turned = quat_change > _POSE_TOLERANCE
        for slot in np.flatnonzero(moved):
            self.nodes[slot].position = pos[slot]
        for slot in np.flatnonzero(turned):
            self.nodes[slot].wxyz = wxyz[slot]
        self._sent_pos[moved], self._sent_wxyz[turned] = pos[moved], wxyz[turned]
        moved |= turned
        return int(moved.sum())

    def highlight(self, elements: Iterable[str]) -> None:
        """Colour the geoms of `elements` (the commanded goal's target elements) and restore the rest."""
        wanted = set(elements)
        for name in self._highlighted ^ wanted:
            for slot in self.element_slots[name]:
                self.nodes[slot].color = HIGHLIGHT_RGB if name in wanted else self._rgb[slot]
        self._highlighted = wanted

    def show_ghost(self, data: mujoco.MjData | None, goal_qpos: dict[str, float]) -> None:
        """A translucent copy of the `goal_qpos` elements posed at their goal joint values, the rest
        of the configuration taken from `data` (None or an empty dict hides the ghost)."""
        for node in self._ghost_nodes:
            node.remove()
        self._ghost_nodes = []
        if data is None or not goal_qpos:
            return
        ghost = self._ghost_data
        ghost.qpos[:] = np.array(data.qpos)
        for name, value in goal_qpos.items():
            ghost.qpos[self._element_qpos[name]] = value
        mujoco.mj_kinematics(self.model, ghost)
        slots = [s for name in goal_qpos for s in self.element_slots[name]]
        wxyz = world_wxyz(np.array(ghost.geom_xmat)[self.geom_ids[slots]])
        for k, slot in enumerate(slots):
            g = int(self.geom_ids[slot])
            node = add_geom(self._scene, f"{self.root}/ghost/geom_{g}", self.model, g, HIGHLIGHT_RGB, GHOST_OPACITY)
            node.position, node.wxyz = ghost.geom_xpos[g], wxyz[k]
            self._ghost_nodes.append(node)

    def remove(self) -> None:
        self.show_ghost(None, {})
        for node in self.nodes:
            node.remove()
        self.nodes = []
