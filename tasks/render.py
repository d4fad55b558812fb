"""A pure-JAX ray caster for MuJoCo primitive scenes: RGB and geom segmentation of mjx.Data.

Every pixel casts one ray from the model's camera (pose from `data.cam_xpos/cam_xmat`, which
`mjx.camlight` computes for fixed, track, trackcom, targetbody and targetbodycom modes; vertical
field of view `cam_fovy`, MuJoCo's default 45 degrees). Each visible geom and site is intersected
analytically in its local frame (plane, sphere, capsule, ellipsoid, cylinder, box) and the nearest
hit wins. Two phases: the loop over primitives (unrolled in Python over a static list) keeps only
the running (depth, id) per pixel, no [geoms x pixels] tensors; then the normal and colour are
computed once per pixel for its winning primitive, from that primitive's gathered frame and size.

Looks close to MuJoCo's OpenGL renderer: geom or material rgba (material colour when the geom keeps
the default rgba, as MuJoCo does), 2D plane textures such as DMC's checker floor sampled from the
model's own texture data, the skybox gradient sampled from its texture, the headlight and the
model's lights (ambient + diffuse + specular, spot cone). Not modelled: shadows, reflections, fog.
Geoms and sites in groups 0-2 are drawn (MuJoCo's default visibility); alpha-0 ones are skipped.

    r = Renderer(mj_model, width=64, height=64, camera=0)
    r.rgb(data)          -> uint8 [H, W, 3]
    r.segmentation(data) -> int32 [H, W] geom id, -1 for background (and for sites)
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

_G = mujoco.mjtGeom
SUPPORTED = {
    int(_G.mjGEOM_PLANE): "plane",
    int(_G.mjGEOM_SPHERE): "sphere",
    int(_G.mjGEOM_CAPSULE): "capsule",
    int(_G.mjGEOM_ELLIPSOID): "ellipsoid",
    int(_G.mjGEOM_CYLINDER): "cylinder",
    int(_G.mjGEOM_BOX): "box",
}
_INF = 1e10
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], np.float32)
_VISIBLE_GROUPS = (0, 1, 2)


@dataclasses.dataclass(frozen=True)
class _Prim:
    """One drawable primitive (a geom or a site), all fields static."""

    kind: str
    index: int  # geom or site id
    is_site: bool
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    specular: float
    shininess: float
    emission: float
    texture: int  # index into Renderer._textures, -1 for none
    texrepeat: tuple[float, float]
    texuniform: bool


def _solve_quadratic(a, b, c):
    """Smallest positive root of a t^2 + 2 b t + c = 0, else _INF (b is the half coefficient)."""
    disc = b * b - a * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    safe_a = jnp.where(jnp.abs(a) < 1e-12, 1e-12, a)
    t0 = (-b - sq) / safe_a
    t1 = (-b + sq) / safe_a
    t = jnp.where(t0 > 1e-6, t0, jnp.where(t1 > 1e-6, t1, _INF))
    return jnp.where(disc >= 0, t, _INF)


def _hit_sphere(o, d, r):
    t = _solve_quadratic(jnp.sum(d * d, -1), jnp.sum(o * d, -1), jnp.sum(o * o, -1) - r * r)
    p = o + t[..., None] * d
    return t, p / r


def _hit_ellipsoid(o, d, size):
    s = jnp.asarray(size)
    t, _ = _hit_sphere(o / s, d / s, 1.0)
    p = o + t[..., None] * d
    n = p / (s * s)
    return t, n


def _hit_plane(o, d, size):
    dz = d[..., 2]
    t = jnp.where(dz < -1e-9, -o[..., 2] / jnp.where(dz < -1e-9, dz, -1.0), _INF)
    p = o + t[..., None] * d
    inside = jnp.ones_like(t, bool)
    if size[0] > 0:
        inside &= jnp.abs(p[..., 0]) <= size[0]
    if size[1] > 0:
        inside &= jnp.abs(p[..., 1]) <= size[1]
    t = jnp.where(inside & (t > 1e-6), t, _INF)
    n = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), p.shape)
    return t, n


def _hit_cylinder_side(o, d, r, h):
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1]
    c = o[..., 0] ** 2 + o[..., 1] ** 2 - r * r
    t = _solve_quadratic(a, b, c)
    z = o[..., 2] + t * d[..., 2]
    t = jnp.where(jnp.abs(z) <= h, t, _INF)
    p = o + t[..., None] * d
    n = p * jnp.array([1.0, 1.0, 0.0])
    return t, n


def _nearest(*hits):
    t, n = hits[0]
    for t2, n2 in hits[1:]:
        closer = t2 < t
        t = jnp.where(closer, t2, t)
        n = jnp.where(closer[..., None], n2, n)
    return t, n


def _hit_capsule(o, d, r, h):
    """Capsule along local z (segment from -h to h, radius r) in two root solves instead of three.

    The ray's entry root into the infinite cylinder (even one behind the camera) tells which part
    it meets first: the side if that entry lies within |z| <= h, else the end sphere on that side.
    A ray that misses the infinite cylinder misses the capsule.
    """
    dz, oz = d[..., 2], o[..., 2]
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = o[..., 0] * d[..., 0] + o[..., 1] * d[..., 1]
    c = o[..., 0] ** 2 + o[..., 1] ** 2 - r * r
    disc = b * b - a * c
    t_entry = (-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / jnp.where(a < 1e-12, 1e-12, a)
    z_entry = oz + t_entry * dz
    side = (jnp.abs(z_entry) <= h) & (t_entry > 1e-6)
    cz = jnp.where(z_entry > 0, h, -h)
    oc = o - jnp.stack([jnp.zeros_like(cz), jnp.zeros_like(cz), cz], -1)
    t_cap = _solve_quadratic(jnp.sum(d * d, -1), jnp.sum(oc * d, -1), jnp.sum(oc * oc, -1) - r * r)
    t = jnp.where(disc >= 0, jnp.where(side, t_entry, t_cap), _INF)
    p = o + t[..., None] * d
    n = p - jnp.stack([jnp.zeros_like(t), jnp.zeros_like(t), jnp.clip(p[..., 2], -h, h)], -1)
    return t, n


def _hit_cylinder(o, d, r, h):
    hits = [_hit_cylinder_side(o, d, r, h)]
    for z, sign in ((h, 1.0), (-h, -1.0)):
        dz = jnp.where(jnp.abs(d[..., 2]) < 1e-9, 1e-9, d[..., 2])
        t = (z - o[..., 2]) / dz
        p = o + t[..., None] * d
        ok = (t > 1e-6) & (p[..., 0] ** 2 + p[..., 1] ** 2 <= r * r)
        n = jnp.broadcast_to(jnp.array([0.0, 0.0, sign]), p.shape)
        hits.append((jnp.where(ok, t, _INF), n))
    return _nearest(*hits)


def _hit_box(o, d, size):
    s = jnp.asarray(size)
    inv = 1.0 / jnp.where(jnp.abs(d) < 1e-12, 1e-12, d)
    t1 = (-s - o) * inv
    t2 = (s - o) * inv
    tmin = jnp.minimum(t1, t2)
    tmax = jnp.maximum(t1, t2)
    t_enter = jnp.max(tmin, -1)
    t_exit = jnp.min(tmax, -1)
    axis = jnp.argmax(tmin, -1)
    ok = (t_enter <= t_exit) & (t_exit > 1e-6)
    t = jnp.where(ok, jnp.where(t_enter > 1e-6, t_enter, t_exit), _INF)
    sign = -jnp.sign(jnp.take_along_axis(d, axis[..., None], -1))[..., 0]
    n = jax.nn.one_hot(axis, 3) * sign[..., None]
    return t, n


def _intersect(prim: _Prim, o, d):
    sx, sy, sz = prim.size
    if prim.kind == "plane":
        return _hit_plane(o, d, prim.size)
    if prim.kind == "sphere":
        return _hit_sphere(o, d, sx)
    if prim.kind == "ellipsoid":
        return _hit_ellipsoid(o, d, prim.size)
    if prim.kind == "capsule":
        return _hit_capsule(o, d, sx, sy)
    if prim.kind == "cylinder":
        return _hit_cylinder(o, d, sx, sy)
    if prim.kind == "box":
        return _hit_box(o, d, prim.size)
    raise AssertionError(prim.kind)


def _texture_2d(model: mujoco.MjModel, tex: int) -> np.ndarray:
    h, w, c = int(model.tex_height[tex]), int(model.tex_width[tex]), int(model.tex_nchannel[tex])
    adr = int(model.tex_adr[tex])
    img = np.asarray(model.tex_data[adr : adr + h * w * c], np.float32).reshape(h, w, c) / 255.0
    return img[..., :3]


def _sky_profile(model: mujoco.MjModel) -> np.ndarray | None:
    """Colour of the skybox as a function of elevation ([N, 3], top to bottom), or None."""
    for tex in range(model.ntex):
        if model.tex_type[tex] == mujoco.mjtTexture.mjTEXTURE_SKYBOX:
            w, c = int(model.tex_width[tex]), int(model.tex_nchannel[tex])
            adr = int(model.tex_adr[tex])
            face = np.asarray(model.tex_data[adr : adr + w * w * c], np.float32).reshape(w, w, c)
            # The median over a row removes the random "stars" of DMC's gradient skybox.
            return np.median(face[..., :3], axis=1) / 255.0
    return None


def _material_rgba(model, rgba, matid):
    if matid >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
        return np.asarray(model.mat_rgba[matid], np.float32)
    return np.asarray(rgba, np.float32)


def _floats3(v) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _floats4(v) -> tuple[float, float, float, float]:
    return float(v[0]), float(v[1]), float(v[2]), float(v[3])


def _mat_params(m: mujoco.MjModel, matid: int) -> tuple[float, float, float]:
    """(specular, shininess, emission) of a material; MuJoCo's defaults without one."""
    if matid < 0:
        return 0.5, 0.5, 0.0
    return float(m.mat_specular[matid]), float(m.mat_shininess[matid]), float(m.mat_emission[matid])


def _site_prim(m: mujoco.MjModel, s: int) -> _Prim | None:
    """Site s as an untextured primitive, None if it is hidden or has no solid shape."""
    if int(m.site_group[s]) not in _VISIBLE_GROUPS:
        return None
    matid = int(m.site_matid[s])
    rgba = _material_rgba(m, m.site_rgba[s], matid)
    if rgba[3] <= 0:
        return None
    stype = int(m.site_type[s])
    if stype not in SUPPORTED or SUPPORTED[stype] == "plane":
        return None  # MuJoCo sites are spheres, capsules, ellipsoids, cylinders or boxes
    spec, shin, emis = _mat_params(m, matid)
    size, colour = _floats3(m.site_size[s]), _floats4(rgba)
    return _Prim(SUPPORTED[stype], s, True, size, colour, spec, shin, emis, -1, (1.0, 1.0), False)


class Renderer:
    """Renders one camera of `mj_model` from mjx.Data (jit- and vmap-able, any JAX backend)."""

    def __init__(self, mj_model: mujoco.MjModel, width: int = 64, height: int = 64, camera=0):
        if isinstance(camera, str):
            cam = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if cam < 0:
                raise ValueError(f"no camera named {camera!r}")
            camera = cam
        if not 0 <= camera < mj_model.ncam:
            raise ValueError(f"camera {camera} out of range: the model has {mj_model.ncam}")
        self.model = mj_model
        self.width, self.height, self.camera = width, height, int(camera)
        self._textures: list[np.ndarray] = []
        self.prims = self._collect_prims(mj_model)
        self._sky_rgb = _sky_profile(mj_model)
        vis = mj_model.vis.headlight
        self._head = (
            bool(vis.active),
            np.asarray(vis.ambient, np.float32),
            np.asarray(vis.diffuse, np.float32),
            np.asarray(vis.specular, np.float32),
        )
        fovy = float(mj_model.cam_fovy[self.camera])
        half_h = np.tan(np.deg2rad(fovy) / 2)
        half_w = half_h * width / height
        xs = (2 * (np.arange(width) + 0.5) / width - 1) * half_w
        ys = (1 - 2 * (np.arange(height) + 0.5) / height) * half_h
        gx, gy = np.meshgrid(xs, ys)
        # Camera frame: x right, y up, looking along -z.
        self._rays_cam = np.stack([gx, gy, -np.ones_like(gx)], -1).reshape(-1, 3).astype(np.float32)

    def _collect_prims(self, m: mujoco.MjModel) -> list[_Prim]:
        """The visible geoms, then the visible sites, as primitives (geoms' 2D textures collected)."""
        tex_cache: dict[int, int] = {}
        prims = [p for g in range(m.ngeom) if (p := self._geom_prim(m, g, tex_cache)) is not None]
        return prims + [p for s in range(m.nsite) if (p := _site_prim(m, s)) is not None]

    def _geom_prim(self, m: mujoco.MjModel, g: int, tex_cache: dict[int, int]) -> _Prim | None:
        """Geom g as a primitive, None if it is hidden; ValueError for a type the renderer lacks."""
        if int(m.geom_group[g]) not in _VISIBLE_GROUPS:
            return None
        matid = int(m.geom_matid[g])
        rgba = _material_rgba(m, m.geom_rgba[g], matid)
        if rgba[3] <= 0:
            return None
        gtype = int(m.geom_type[g])
        if gtype not in SUPPORTED:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"#{g}"
            raise ValueError(
                f"geom {name!r} has type {mujoco.mjtGeom(gtype).name}, which the renderer "
                f"does not support (supported: {sorted(SUPPORTED.values())})"
            )
        tex, rep, uni = self._texture_of(m, matid, tex_cache)
        spec, shin, emis = _mat_params(m, matid)
        size, colour = _floats3(m.geom_size[g]), _floats4(rgba)
        return _Prim(SUPPORTED[gtype], g, False, size, colour, spec, shin, emis, tex, rep, uni)

    def _texture_of(self, m: mujoco.MjModel, matid: int, tex_cache: dict[int, int]):
        """(texture index in self._textures or -1, repeat, uniform) of material matid's 2D texture."""
        if matid < 0:
            return -1, (1.0, 1.0), False
        texids = np.atleast_1d(m.mat_texid[matid])
        tex = int(texids[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)]) if texids.size > 1 else int(texids[0])
        if tex < 0 or m.tex_type[tex] != mujoco.mjtTexture.mjTEXTURE_2D:
            return -1, (1.0, 1.0), False
        if tex not in tex_cache:
            tex_cache[tex] = len(self._textures)
            self._textures.append(_texture_2d(m, tex))
        rep = tuple(float(v) for v in m.mat_texrepeat[matid])
        return tex_cache[tex], rep, bool(m.mat_texuniform[matid])

    # ------------------------------------------------------------------ casting
    def _camera_rays(self, data):
        pos = data.cam_xpos[self.camera]
        mat = data.cam_xmat[self.camera].reshape(3, 3)
        d = self._rays_cam @ mat.T
        d = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
        o = jnp.broadcast_to(pos, d.shape)
        return o, d

    def _frames(self, data):
        """World positions [P, 3] and rotations [P, 3, 3] of all primitives."""
        pos = [data.site_xpos[p.index] if p.is_site else data.geom_xpos[p.index] for p in self.prims]
        mat = [data.site_xmat[p.index] if p.is_site else data.geom_xmat[p.index] for p in self.prims]
        return jnp.stack(pos), jnp.stack(mat).reshape(-1, 3, 3)

    def _nearest_prim(self, data):
        """Phase 1: hit distance of every ray with every primitive; only the nearest is kept.

        Returns (t [npix], prim index [npix] (-1 for no hit), ray dirs [npix, 3], frames). The
        camera is one point, so each primitive needs the ray origin in its frame once, not per pixel;
        the per-primitive normals computed inside the hit functions are unused here and XLA drops them.
        """
        o, d = self._camera_rays(data)
        pos, mat = self._frames(data)
        cam = o[:1]
        best_t = jnp.full((o.shape[0],), _INF)
        best_i = jnp.full((o.shape[0],), -1, jnp.int32)
        for k, prim in enumerate(self.prims):
            t, _ = _intersect(prim, (cam - pos[k]) @ mat[k], d @ mat[k])
            closer = t < best_t
            best_t = jnp.where(closer, t, best_t)
            best_i = jnp.where(closer, k, best_i)
        return best_t, best_i, d, (pos, mat)

    def _surface(self, data, t, idx, d, frames):
        """Phase 2: normal (world) and base colour at each pixel's hit, for its winning primitive."""
        pos, mat = frames
        k = jnp.maximum(idx, 0)
        cam = data.cam_xpos[self.camera]
        p = cam + t[:, None] * d
        m = mat[k]  # [npix, 3, 3]
        pl = jnp.einsum("pi,pij->pj", p - pos[k], m)  # local hit point
        kinds = ["plane", "sphere", "ellipsoid", "capsule", "cylinder", "box"]
        code = jnp.asarray([kinds.index(pr.kind) for pr in self.prims], jnp.int32)[k]
        size = jnp.asarray([pr.size for pr in self.prims], jnp.float32)[k]
        safe = jnp.maximum(size, 1e-9)
        z_axis = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), pl.shape)
        capsule = pl - jnp.stack(
            [jnp.zeros_like(t), jnp.zeros_like(t), jnp.clip(pl[:, 2], -size[:, 1], size[:, 1])], -1
        )
        radial = jnp.sqrt(pl[:, 0] ** 2 + pl[:, 1] ** 2)
        on_cap = (size[:, 1] - jnp.abs(pl[:, 2])) < (size[:, 0] - radial)
        cylinder = jnp.where(on_cap[:, None], z_axis * jnp.sign(pl[:, 2:3]), pl * jnp.array([1.0, 1.0, 0.0]))
        rel = jnp.abs(pl) / safe
        box = jax.nn.one_hot(jnp.argmax(rel, -1), 3) * jnp.sign(pl)
        normals = jnp.stack([z_axis, pl, pl / safe**2, capsule, cylinder, box])  # [6, npix, 3]
        nl = jnp.take_along_axis(normals, code[None, :, None], 0)[0]
        n = jnp.einsum("pij,pj->pi", m, nl)
        n = n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-9)
        colour = jnp.asarray([pr.rgba[:3] for pr in self.prims], jnp.float32)[k]
        for j, prim in enumerate(self.prims):
            if prim.texture >= 0:  # few: DMC's floors
                colour = jnp.where((idx == j)[:, None], self._texture_colour(prim, pl), colour)
        return n, colour

    def _cast(self, data):
        """Nearest hit per pixel: (t [P], normal [P,3] world, base rgb [P,3], prim index [P], dirs)."""
        t, idx, d, frames = self._nearest_prim(data)
        n, colour = self._surface(data, t, idx, d, frames)
        return t, n, colour, idx, d

    def _texture_colour(self, prim: _Prim, p_local):
        img = jnp.asarray(self._textures[prim.texture])
        h, w = img.shape[:2]
        rx, ry = prim.texrepeat
        if prim.texuniform:
            u, v = p_local[:, 0] * rx, p_local[:, 1] * ry
        else:
            sx, sy = max(prim.size[0], 1e-6), max(prim.size[1], 1e-6)
            u = (p_local[:, 0] / (2 * sx) + 0.5) * rx
            v = (p_local[:, 1] / (2 * sy) + 0.5) * ry
        col = jnp.clip(jnp.floor((u - jnp.floor(u)) * w).astype(jnp.int32), 0, w - 1)
        row = jnp.clip(jnp.floor((v - jnp.floor(v)) * h).astype(jnp.int32), 0, h - 1)
        return img[row, col]

    def _sky(self, d):
        if self._sky_rgb is None:
            return jnp.zeros_like(d)
        prof = jnp.asarray(self._sky_rgb)
        n = prof.shape[0]
        horiz = jnp.maximum(jnp.maximum(jnp.abs(d[:, 0]), jnp.abs(d[:, 1])), 1e-6)
        s = jnp.clip(d[:, 2] / horiz, -1.0, 1.0)
        row = jnp.clip(jnp.round((1 - s) / 2 * (n - 1)).astype(jnp.int32), 0, n - 1)
        return prof[row]

    def _shade(self, data, t, n, base, idx, d):
        p = jnp.asarray(data.cam_xpos[self.camera]) + t[:, None] * d
        view = -d
        # Two-sided lighting as in MuJoCo: normals face the viewer.
        n = jnp.where(jnp.sum(n * view, -1, keepdims=True) < 0, -n, n)
        prim_spec = jnp.asarray([pr.specular for pr in self.prims] + [0.0])
        prim_shin = jnp.asarray([pr.shininess for pr in self.prims] + [0.5])
        prim_emis = jnp.asarray([pr.emission for pr in self.prims] + [0.0])
        spec_k = prim_spec[idx][:, None]
        shin = prim_shin[idx][:, None] * 128.0
        colour = base * prim_emis[idx][:, None]
        m = self.model
        lights = []
        active, amb, dif, spc = self._head
        if active:
            lights.append((view, jnp.ones_like(t), amb, dif, spc))
        for li in range(m.nlight):
            if not m.light_active[li]:
                continue
            lpos, lxdir = self._light_pose(data, li)
            if m.light_type[li] == mujoco.mjtLightType.mjLIGHT_DIRECTIONAL:
                ldir = jnp.broadcast_to(-lxdir, p.shape)
                att = jnp.ones_like(t)
            else:
                to_l = lpos - p
                dist = jnp.linalg.norm(to_l, axis=-1, keepdims=True)
                ldir = to_l / jnp.maximum(dist, 1e-9)
                cos_spot = jnp.sum(-ldir * lxdir, -1)
                cutoff = np.cos(np.deg2rad(float(m.light_cutoff[li])))
                att = jnp.where(cos_spot >= cutoff, jnp.maximum(cos_spot, 0) ** float(m.light_exponent[li]), 0.0)
                a0, a1, a2 = (float(v) for v in m.light_attenuation[li])
                att = att / (a0 + a1 * dist[:, 0] + a2 * dist[:, 0] ** 2)
            lights.append(
                (
                    ldir,
                    att,
                    np.asarray(m.light_ambient[li], np.float32),
                    np.asarray(m.light_diffuse[li], np.float32),
                    np.asarray(m.light_specular[li], np.float32),
                )
            )
        for ldir, att, amb, dif, spc in lights:
            ndl = jnp.maximum(jnp.sum(n * ldir, -1, keepdims=True), 0.0)
            half = ldir + view
            half = half / jnp.maximum(jnp.linalg.norm(half, axis=-1, keepdims=True), 1e-9)
            ndh = jnp.maximum(jnp.sum(n * half, -1, keepdims=True), 0.0)
            colour = colour + base * jnp.asarray(amb)
            colour = colour + att[:, None] * (
                base * jnp.asarray(dif) * ndl + spec_k * jnp.asarray(spc) * ndh**shin * (ndl > 0)
            )
        hit = (idx >= 0)[:, None]
        return jnp.where(hit, jnp.clip(colour, 0.0, 1.0), self._sky(d))

    def _light_pose(self, data, li):
        """World position and direction of light li (mjx.Data keeps no light poses)."""
        m = self.model
        body, mode = int(m.light_bodyid[li]), int(m.light_mode[li])
        if mode == mujoco.mjtCamLight.mjCAMLIGHT_TRACK:
            return data.xpos[body] + m.light_pos0[li], jnp.asarray(m.light_dir0[li])
        if mode in (
            mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
            mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODYCOM,
        ):
            return data.subtree_com[body] + m.light_poscom0[li], jnp.asarray(m.light_dir0[li])
        mat = data.xmat[body].reshape(3, 3)
        return data.xpos[body] + mat @ m.light_pos[li], mat @ m.light_dir[li]

    # ------------------------------------------------------------------ public
    def rgb(self, data) -> jax.Array:
        """uint8 [H, W, 3] image of `data` (positions and camera poses must be current)."""
        t, n, base, idx, d = self._cast(data)
        img = self._shade(data, t, n, base, idx, d)
        img = jnp.round(img * 255.0).astype(jnp.uint8)
        return img.reshape(self.height, self.width, 3)

    def segmentation(self, data) -> jax.Array:
        """int32 [H, W] geom id per pixel; -1 for background and for pixels showing a site."""
        _, idx, _, _ = self._nearest_prim(data)
        ids = jnp.asarray([-1 if p.is_site else p.index for p in self.prims] + [-1], jnp.int32)
        return ids[idx].reshape(self.height, self.width)
