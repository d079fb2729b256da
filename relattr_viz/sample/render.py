"""A small vectorised ray caster for the sample campus: the forward camera's view at a pose.

Per image column one ray is cast in the 2D world against building walls (front faces only), tree
trunks/crowns and lamp posts; the nearest ``layers`` hits are painted far to near with perspective
heights, so a tall building behind a low one, or trees behind trees, still show. Below the horizon
every pixel's ray is projected onto the ground and coloured by the ground map (road, lawn, field,
snow, ...) and the cast-shadow map; above it a sky gradient with a sun glow and clouds. Distance
haze, sun-dependent wall and crown shading and a :class:`~relattr_viz.sample.season.Season`
complete the look. The camera is a pinhole (72 degrees horizontal field of view by default) 1.7 m
above the ground, tilted 6 degrees up, pitched and rolled with the robot. Output is an upright BGR
``uint8`` image.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError
from relattr_viz.sample.season import Season
from relattr_viz.sample.shadow import SHADOW_RES, shadow_map
from relattr_viz.sample.textures import ground_palette, noise_tiles
from relattr_viz.sample.world import Ground, World

__all__ = ["Renderer"]

F = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


class Renderer:
    """Renders upright ``height x width`` BGR views of ``world`` in ``season``.

    ``hfov_deg`` is the horizontal field of view, ``camera_height`` metres above the ground,
    ``tilt_deg`` how far the camera looks up from the robot's forward axis (less road, more scene),
    ``max_range`` the distance beyond which walls and trees are not drawn, ``layers`` how many hits
    per column are painted.
    """

    def __init__(
        self,
        world: World,
        season: Season,
        width: int = 308,
        height: int = 404,
        hfov_deg: float = 72.0,
        camera_height: float = 1.7,
        tilt_deg: float = 6.0,
        max_range: float = 260.0,
        layers: int = 10,
    ) -> None:
        if width < 8 or height < 8:
            raise ConfigError(f"image size {width} x {height} is too small (at least 8 x 8)")
        self.world, self.season = world, season
        self.width, self.height = width, height
        self.cam_h, self.max_range, self.layers = camera_height, max_range, layers
        self.tilt = float(np.deg2rad(tilt_deg))
        self.f = 0.5 * width / np.tan(np.deg2rad(hfov_deg) / 2)
        self.theta = np.arctan((np.arange(width) + 0.5 - width / 2) / self.f)
        self.rows = np.arange(height, dtype=np.float64) + 0.5
        self.tex_fine, self.tex_coarse, self.tex_leaf = noise_tiles(world.seed)
        self.ground_rgb, self.ground_tex = ground_palette(season)
        az, el = np.deg2rad(season.sun_azimuth), np.deg2rad(season.sun_elevation)
        self.sun = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        self.shadow = shadow_map(world, season)
        self._prepare_walls()
        self._prepare_trees()

    def _prepare_walls(self) -> None:
        p0s, p1s, normals, shade, height, colour, wcol, floor, spacing = [], [], [], [], [], [], [], [], []
        for b in self.world.buildings:
            c = b.corners()
            centre = c.mean(axis=0)
            for k in range(4):
                a, e = c[k], c[(k + 1) % 4]
                n = np.array([e[1] - a[1], -(e[0] - a[0])])
                n /= np.linalg.norm(n)
                if np.dot(n, 0.5 * (a + e) - centre) < 0:
                    n = -n
                p0s.append(a)
                p1s.append(e)
                normals.append(n)
                lam = max(0.0, float(np.dot(n, self.sun[:2])))
                shade.append(self.season.ambient + self.season.diffuse * lam)
                height.append(b.height)
                colour.append(b.colour)
                wcol.append(b.window_colour)
                floor.append(b.floor_height)
                spacing.append(b.window_spacing)
        self.w_p0 = np.array(p0s, np.float64).reshape(-1, 2)
        self.w_e = np.array(p1s, np.float64).reshape(-1, 2) - self.w_p0
        self.w_len = np.hypot(self.w_e[:, 0], self.w_e[:, 1])
        self.w_n = np.array(normals, np.float64).reshape(-1, 2)
        self.w_mid = self.w_p0 + 0.5 * self.w_e
        self.w_shade = np.array(shade, np.float32)
        self.w_height = np.array(height, np.float64)
        self.w_colour = np.array(colour, np.float32).reshape(-1, 3)
        self.w_wcol = np.array(wcol, np.float32).reshape(-1, 3)
        self.w_floor = np.array(floor, np.float64)
        self.w_spacing = np.array(spacing, np.float64)

    def _prepare_trees(self) -> None:
        """Trees and lamp posts share the circle arrays; a pole is a trunk without a crown."""
        trees, poles = self.world.trees, self.world.poles
        cs = [[t.north, t.east] for t in trees] + [[p.north, p.east] for p in poles]
        self.t_c = np.array(cs, np.float64).reshape(-1, 2)
        self.t_r = np.array([t.radius for t in trees] + [0.1] * len(poles), np.float64)
        self.t_h = np.array([t.height for t in trees] + [p.height for p in poles], np.float64)
        self.t_base = np.array([t.crown_base for t in trees] + [p.height for p in poles], np.float64)
        self.t_conifer = np.array([t.conifer for t in trees] + [False] * len(poles), bool)
        self.t_pole = np.array([False] * len(trees) + [True] * len(poles), bool)
        self.t_tint = np.array([t.tint for t in trees] + [0.0] * len(poles), np.float32)

    # ------------------------------------------------------------------ drawing
    def render(
        self, north: float, east: float, yaw: float, pitch: float = 0.0, roll: float = 0.0
    ) -> npt.NDArray[np.uint8]:
        """The upright ``(height, width, 3)`` BGR view from ``(north, east)`` facing ``yaw``."""
        alpha = yaw + self.theta
        dirs = np.stack([np.cos(alpha), np.sin(alpha)], axis=1)
        cy = self.height / 2 + self.f * np.tan(pitch + self.tilt)
        img = self._sky(alpha, cy)
        self._ground(img, north, east, dirs, cy)
        self._objects(img, np.array([north, east]), dirs, cy)
        img *= self.season.exposure
        out = np.asarray(cv2.GaussianBlur(np.clip(img, 0, 255).astype(np.uint8), (3, 3), 0.6), dtype=np.uint8)
        if roll != 0.0:
            m = cv2.getRotationMatrix2D((self.width / 2, self.height / 2), float(np.rad2deg(roll)), 1.0)
            warped = cv2.warpAffine(
                out, m, (self.width, self.height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
            )
            out = np.asarray(warped, dtype=np.uint8)
        return np.ascontiguousarray(out)

    def _sky(self, alpha: npt.NDArray[np.float64], cy: float) -> F:
        """The sky gradient, sun glow and clouds; rows below the horizon get the horizon colour."""
        s = self.season
        img = np.empty((self.height, self.width, 3), np.float32)
        img[:] = np.array(s.sky_horizon, np.float32)
        n_sky = int(np.clip(np.ceil(cy) + 1, 0, self.height))
        if n_sky == 0:
            return img
        # The sky is smooth: shade every second row and column, then scale up.
        rows, theta, alpha = self.rows[:n_sky:2], self.theta[::2], alpha[::2]
        el = np.arctan((cy - rows)[:, None] * np.cos(theta)[None, :] / self.f)
        t = (np.clip(el / 1.2, 0, 1) ** 0.6).astype(np.float32)
        zen, hor = np.array(s.sky_zenith, np.float32), np.array(s.sky_horizon, np.float32)
        sky = hor + (zen - hor) * t[..., None]
        cos_el = np.cos(el)
        cosang = (
            cos_el * (np.cos(alpha) * self.sun[0] + np.sin(alpha) * self.sun[1])[None, :]
            + np.sin(el) * self.sun[2]
        )
        glow = s.sun_glow * (np.exp((cosang - 1) / 0.004) + 0.35 * np.exp((cosang - 1) / 0.15))
        # Clouds: a noise layer on a plane 800 m up, seen in perspective.
        reach = 800.0 / np.tan(np.clip(el, 0.03, None))
        cu = (reach * np.cos(alpha)[None, :] / 22.0).astype(np.int64) % 1024
        cv = (reach * np.sin(alpha)[None, :] / 22.0).astype(np.int64) % 1024
        cl = self.tex_coarse[cu, cv]
        cover = (np.clip((cl - 0.85 + 0.5 * s.clouds) * 4.0, 0, 1) * (el > 0)).astype(np.float32)
        cover *= np.clip(el / 0.05, 0, 1).astype(np.float32)
        cloud_col = np.float32(240 if not s.snow else 185)
        sky = sky * (1 - cover[..., None]) + cloud_col * (0.8 + 0.25 * cl[..., None]) * cover[..., None]
        sky += (255 * glow * (1 - 0.6 * cover))[..., None]
        img[:n_sky] = cv2.resize(sky.astype(np.float32), (self.width, n_sky), interpolation=cv2.INTER_LINEAR)
        return img

    def _ground(self, img: F, north: float, east: float, dirs: npt.NDArray[np.float64], cy: float) -> None:
        w = self.world
        below = self.rows > cy + 0.5
        if not below.any():
            return
        rows = self.rows[below]
        z = self.f * self.cam_h / (rows - cy)
        r = np.minimum(z[:, None] / np.cos(self.theta)[None, :], 3000.0)
        pn = north + r * dirs[None, :, 0]
        pe = east + r * dirs[None, :, 1]
        gi = np.floor((pn - w.ground_origin[0]) / w.ground_res).astype(np.int64)
        gj = np.floor((pe - w.ground_origin[1]) / w.ground_res).astype(np.int64)
        inside = (gi >= 0) & (gi < w.ground.shape[0]) & (gj >= 0) & (gj < w.ground.shape[1])
        cls = np.where(
            inside,
            w.ground[np.clip(gi, 0, w.ground.shape[0] - 1), np.clip(gj, 0, w.ground.shape[1] - 1)],
            Ground.FIELD.value,
        )
        fine = self.tex_fine[(pn * 14).astype(np.int64) % 256, (pe * 14).astype(np.int64) % 256]
        coarse = self.tex_coarse[(pn * 2).astype(np.int64) % 1024, (pe * 2).astype(np.int64) % 1024]
        fade = np.exp(-r / 12.0)
        mod = 1 + self.ground_tex[cls] * ((fine - 0.5) * 1.6 * fade + (coarse - 0.5) * 0.5)
        col = self.ground_rgb[cls] * mod[..., None]
        if self.season.snow:
            # Slush and snow patches on asphalt.
            asphalt = (
                (cls == Ground.ROAD.value) | (cls == Ground.PARKING.value) | (cls == Ground.MARKING.value)
            )
            patch = np.clip((coarse - 0.68) * 4, 0, 1) * asphalt
            col = col * (1 - patch[..., None]) + np.float32(215) * patch[..., None]
        si = np.clip((pn - w.ground_origin[0]) / SHADOW_RES, 0, self.shadow.shape[0] - 1).astype(np.int64)
        sj = np.clip((pe - w.ground_origin[1]) / SHADOW_RES, 0, self.shadow.shape[1] - 1).astype(np.int64)
        light = (0.8 + 0.25 * max(self.sun[2], 0.0)) * (1 - self.season.shadow * self.shadow[si, sj])
        col = col * light[..., None].astype(np.float32)
        haze = 1 - np.exp(-r / self.season.haze_distance)
        col = col * (1 - haze[..., None]) + np.array(self.season.haze, np.float32) * haze[..., None]
        img[below] = col.astype(np.float32)

    def _objects(
        self, img: F, pos: npt.NDArray[np.float64], dirs: npt.NDArray[np.float64], cy: float
    ) -> None:
        hits = self._hits(pos, dirs)
        if hits is None:
            return
        wsel, tsel, sw, tc, bt, dist = hits
        ns, nt = len(wsel), len(tsel)
        k = min(self.layers, ns + nt)
        if k < ns + nt:
            idx = np.argpartition(dist, k - 1, axis=1)[:, :k]
        else:
            idx = np.tile(np.arange(ns + nt), (self.width, 1))
        d_k = np.take_along_axis(dist, idx, axis=1)
        order = np.argsort(-d_k, axis=1, kind="stable")
        idx = np.take_along_axis(idx, order, axis=1)
        d_k = np.take_along_axis(d_k, order, axis=1)
        cos_t = np.cos(self.theta)
        for layer in range(idx.shape[1]):
            oi, d = idx[:, layer], d_k[:, layer]
            valid = np.isfinite(d)
            cw = np.flatnonzero(valid & (oi < ns))
            if len(cw):
                li = oi[cw]
                depth = np.maximum(d[cw] * cos_t[cw], 0.3)
                self._paint_wall(img, cy, cw, wsel[li], sw[cw, li], depth, d[cw])
            ct = np.flatnonzero(valid & (oi >= ns))
            if len(ct):
                li = oi[ct] - ns
                depth = np.maximum(tc[ct, li] * cos_t[ct], 0.3)
                self._paint_tree(img, cy, ct, tsel[li], bt[ct, li], depth, d[ct])

    def _hits(
        self, pos: npt.NDArray[np.float64], dirs: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], F64, F64, F64, F64] | None:
        """Each column's ray against the walls and trees in range: (walls, trees, where along each
        wall, distance to each tree's centre along the ray, signed miss distance, the distance of
        every hit (inf: a miss; walls first, then trees)). None when nothing is in range."""
        wsel = (
            np.flatnonzero(np.hypot(*(self.w_mid - pos).T) < self.max_range + 0.5 * self.w_len)
            if len(self.w_mid)
            else np.zeros(0, np.int64)
        )
        tsel = (
            np.flatnonzero(np.hypot(*(self.t_c - pos).T) < self.max_range)
            if len(self.t_c)
            else np.zeros(0, np.int64)
        )
        if len(wsel) + len(tsel) == 0:
            return None
        dx, dy = dirs[:, 0:1], dirs[:, 1:2]
        # Walls: ray p + t d against segment p0 + s e (front faces only).
        rel = self.w_p0[wsel] - pos
        ex, ey = self.w_e[wsel, 0][None, :], self.w_e[wsel, 1][None, :]
        denom = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            tw = (rel[:, 0][None, :] * ey - rel[:, 1][None, :] * ex) / denom
            sw = (rel[:, 0][None, :] * dy - rel[:, 1][None, :] * dx) / denom
        facing = (dx * self.w_n[wsel, 0][None, :] + dy * self.w_n[wsel, 1][None, :]) < 0
        okw = facing & (tw > 0.5) & (sw >= 0) & (sw <= 1) & (tw < self.max_range)
        # Trees: ray against a circle; ``bt`` is the signed miss distance.
        relt = self.t_c[tsel] - pos
        tc = dx * relt[:, 0][None, :] + dy * relt[:, 1][None, :]
        bt = dx * relt[:, 1][None, :] - dy * relt[:, 0][None, :]
        rt = self.t_r[tsel][None, :]
        # Poles are at least a pixel wide at any distance, so they do not flicker in and out.
        rt = np.where(self.t_pole[tsel][None, :], np.maximum(rt, 0.6 * np.abs(tc) / self.f), rt)
        okt = (np.abs(bt) < rt) & (tc > rt + 0.5)
        dist = np.concatenate(
            [np.where(okw, tw, np.inf), np.where(okt, tc - np.sqrt(np.maximum(rt**2 - bt**2, 0)), np.inf)],
            axis=1,
        )
        return wsel, tsel, sw, tc, bt, dist

    def _rows(
        self, cy: float, depth: npt.NDArray[np.float64], top: npt.NDArray[np.float64]
    ) -> tuple[int, int, npt.NDArray[np.float64]]:
        """The row range that objects of height ``top`` at ``depth`` can cover, and each pixel's height."""
        v_top = cy + self.f * (self.cam_h - top) / depth
        v_bot = cy + self.f * self.cam_h / depth
        r0 = int(np.clip(np.floor(v_top.min()) - 1, 0, self.height))
        r1 = int(np.clip(np.ceil(v_bot.max()) + 1, 0, self.height))
        h = self.cam_h - (self.rows[r0:r1] - cy)[:, None] * (depth / self.f)[None, :]
        return r0, r1, h

    def _composite(
        self,
        img: F,
        r0: int,
        r1: int,
        cols: npt.NDArray[np.int64],
        m: npt.NDArray[np.bool_],
        c: F,
        dist: npt.NDArray[np.float64],
    ) -> None:
        """Haze ``c`` by distance and paint it where ``m`` holds into ``img[r0:r1, cols]``."""
        if r1 <= r0 or not m.any():
            return
        haze = (1 - np.exp(-dist / self.season.haze_distance)).astype(np.float32)
        c = c * (1 - haze)[None, :, None] + np.array(self.season.haze, np.float32) * haze[None, :, None]
        sub = img[r0:r1, cols]
        sub[m] = c[m]
        img[r0:r1, cols] = sub

    def _paint_wall(
        self,
        img: F,
        cy: float,
        cols: npt.NDArray[np.int64],
        wi: npt.NDArray[np.int64],
        s: npt.NDArray[np.float64],
        depth: npt.NDArray[np.float64],
        dist: npt.NDArray[np.float64],
    ) -> None:
        top = self.w_height[wi]
        r0, r1, h = self._rows(cy, depth, top)
        m = (h >= 0) & (h <= top[None, :])
        u = s * self.w_len[wi]
        fu = (u / self.w_spacing[wi]) % 1.0
        fh = (h / self.w_floor[wi][None, :]) % 1.0
        win = (
            ((fu > 0.22) & (fu < 0.78))[None, :]
            & (fh > 0.3)
            & (fh < 0.8)
            & (h > 1.0)
            & (h < top[None, :] - 0.8)
        )
        px = self.f / depth * np.minimum(self.w_spacing[wi], self.w_floor[wi])
        sharp = np.clip((px - 2.0) / 4.0, 0, 1).astype(np.float32)
        mix = win.astype(np.float32) * sharp[None, :] + 0.28 * (1 - sharp[None, :])
        # Darker cornice at the top and a darker plinth at the bottom.
        dim = np.where((h > top[None, :] - 0.6) | (h < 0.4), np.float32(0.72), np.float32(1.0))
        base = self.w_colour[wi] * self.w_shade[wi][:, None]
        glass = self.w_wcol[wi] * (0.8 + 0.4 * self.w_shade[wi][:, None])
        # Each pane a little different (blinds, reflections), fixed per window.
        pane_u = (np.floor(u / self.w_spacing[wi]).astype(np.int64) * 13 + wi * 7) % 128
        pane_v = (np.floor(h / self.w_floor[wi][None, :]).astype(np.int64) * 29) % 128
        pane = (0.65 + 0.7 * self.tex_leaf[pane_v, pane_u[None, :]])[..., None]
        c = (base[None] * (1 - mix[..., None]) + glass[None] * pane * mix[..., None]) * dim[..., None]
        self._composite(img, r0, r1, cols, m, c.astype(np.float32), dist)

    def _paint_tree(
        self,
        img: F,
        cy: float,
        cols: npt.NDArray[np.int64],
        ti: npt.NDArray[np.int64],
        b: npt.NDArray[np.float64],
        depth: npt.NDArray[np.float64],
        dist: npt.NDArray[np.float64],
    ) -> None:
        r, top, base = self.t_r[ti], self.t_h[ti], self.t_base[ti]
        con = self.t_conifer[ti]
        r0, r1, h = self._rows(cy, depth, top)
        q = np.clip(b / r, -1, 1)
        hc, hh = 0.5 * (top + base), 0.5 * (top - base)
        ext = hh * np.sqrt(1 - q**2)
        crown_round = np.abs(h - hc[None, :]) <= ext[None, :]
        wcone = r[None, :] * (top[None, :] - h) / np.maximum(top - base, 0.1)[None, :]
        crown_cone = (h >= base[None, :]) & (h <= top[None, :]) & (np.abs(b)[None, :] <= wcone)
        pole = self.t_pole[ti]
        crown = np.where(con[None, :], crown_cone, crown_round) & ~pole[None, :]
        # Leaf texture in tree-local coordinates, so it sticks to the tree as the robot moves.
        tu = ((b * 5 + ti * 37.0) % 128).astype(np.int64)
        tv = (np.abs(h) * 5 + (ti * 11.0)[None, :]).astype(np.int64) % 128
        nz = self.tex_leaf[tv, tu[None, :]]
        side = (0.75 + 0.35 * q * np.sign(self.sun[1] + 1e-9)).astype(np.float32)
        tint = self.t_tint[ti]
        green = np.stack([40 + 10 * tint, 120 + 25 * tint, 60 + 20 * tint], axis=1).astype(np.float32)
        dark_green = np.stack([45 + 5 * tint, 85 + 10 * tint, 40 + 5 * tint], axis=1).astype(np.float32)
        shade = ((0.55 + 0.7 * nz) * side[None, :])[..., None]
        if self.season.foliage:
            leafy = crown & (nz > 0.3)
            col = np.where(con[None, :, None], dark_green[None], green[None]) * shade
        else:
            leafy = crown & np.where(con[None, :], nz > 0.3, nz > 0.58)
            twigs = np.array([70, 80, 90], np.float32) * (0.7 + 0.5 * nz[..., None])
            cone_col = np.where((nz > 0.72)[..., None], np.float32(225), dark_green[None] * shade)
            col = np.where(con[None, :, None], cone_col, twigs)
        trunk_r = np.where(pole, np.maximum(r, 0.6 * depth / self.f), np.maximum(0.035 * top, 0.12))
        trunk_top = np.where(pole, top, np.where(con, base + 1, hc))
        trunk = (np.abs(b) < trunk_r)[None, :] & (h >= 0) & (h < trunk_top[None, :])
        bark = np.where(
            pole[:, None], np.array([95, 95, 100], np.float32), np.array([45, 55, 70], np.float32)
        )
        trunk_col = bark[None] * (0.8 + 0.4 * side[None, :, None])
        m = leafy | trunk
        c = np.where((trunk & ~leafy)[..., None], trunk_col, col)
        self._composite(img, r0, r1, cols, m, c.astype(np.float32), dist)
