"""The ground of a scene: the map mask (drivable surface) and the ground's colour texture.

Both are rasters at ``MAP_RESOLUTION`` m/pixel in the devkit's ``MapMask`` layout: global
``(x, y)`` sits at pixel ``(col, row) = (x / res, H - y / res)``, so the raster covers global
``[0, W * res] x [0, H * res]``. The generator shifts each scene's road so that the region the
cameras see lies inside that square.
"""
from __future__ import annotations

import cv2
import numpy as np

from dort_plugin.datasets.synthetic.world import LANE_LINES, ROAD_BANDS, ROAD_MARGIN, RoadPath

MAP_RESOLUTION = 0.1
_LATERAL_MARGIN = 70.0  # m of ground on either side of the ego's path
_COLOURS = {"road": (95, 98, 100), "sidewalk": (150, 160, 168)}  # BGR
GRASS = (55, 115, 75)
_NOISE_TILE = 512
_LINE_COLOUR = (230, 235, 235)


class Ground:
    """Map mask and texture around the ego's path; shifts ``path`` into positive coordinates.

    Args:
        path: the scene's road (shifted in place).
        ego_arc_range: (s_first, s_last) arc lengths of the ego during the scene.
        rng: source of the texture noise.
    """

    def __init__(self, path: RoadPath, ego_arc_range: tuple[float, float], rng: np.random.Generator):
        s = np.arange(ego_arc_range[0] - ROAD_MARGIN, ego_arc_range[1] + ROAD_MARGIN, 1.0)
        s = s[(s >= path.s[0]) & (s <= path.s[-1])]
        x, y, _ = path.pose(s)
        lo = np.array([x.min(), y.min()]) - _LATERAL_MARGIN
        hi = np.array([x.max(), y.max()]) + _LATERAL_MARGIN
        path.shift(-lo)
        self.shape = tuple(int(n) for n in np.ceil((hi - lo)[::-1] / MAP_RESOLUTION))  # (rows, cols)
        self.mask = np.zeros(self.shape, np.uint8)
        albedo = np.empty(self.shape + (3,), np.uint8)
        albedo[:] = GRASS
        for a, b, kind in ROAD_BANDS:
            polygon = np.concatenate([self._pixels(*path.pose(s, a)[:2]),
                                      self._pixels(*path.pose(s[::-1], b)[:2])])
            cv2.fillPoly(albedo, [polygon], _COLOURS[kind])
            if kind == "road":
                cv2.fillPoly(self.mask, [polygon], 255)
        for offset, style in LANE_LINES:
            line = self._pixels(*path.pose(s, offset)[:2])
            if style == "solid":
                cv2.polylines(albedo, [line], False, _LINE_COLOUR, 2)
            else:  # 3 m dashes every 9 m
                for i in range(0, len(line) - 3, 9):
                    cv2.polylines(albedo, [line[i:i + 4]], False, _LINE_COLOUR, 2)
        for a, b, kind in ROAD_BANDS:  # 1 m paving joints across the sidewalks
            if kind == "sidewalk":
                ends = np.stack([self._pixels(*path.pose(s, a)[:2]), self._pixels(*path.pose(s, b)[:2])], 1)
                cv2.polylines(albedo, list(ends), False, (120, 128, 135), 1)
        self.albedo = albedo
        # Texture noise tiled over the world (every 51.2 m): ~1 m blotches plus 0.1 m grain.
        coarse = rng.normal(0, 10, size=(_NOISE_TILE // 10, _NOISE_TILE // 10)).astype(np.float32)
        coarse = cv2.resize(np.tile(coarse, (3, 3)), (3 * _NOISE_TILE, 3 * _NOISE_TILE),
                            interpolation=cv2.INTER_CUBIC)[_NOISE_TILE:2 * _NOISE_TILE, _NOISE_TILE:2 * _NOISE_TILE]
        self.noise = coarse + rng.normal(0, 7, size=(_NOISE_TILE, _NOISE_TILE)).astype(np.float32)

    def _pixels(self, x, y) -> np.ndarray:
        """(M, 2) int32 raster (col, row) of global points."""
        return np.stack([x / MAP_RESOLUTION, self.shape[0] - y / MAP_RESOLUTION], 1).round().astype(np.int32)

    def sample(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear ground colour at global points.

        Args:
            xy: (H, W, 2) finite global coordinates.

        Returns:
            (H, W, 3) float32 BGR (grass colour outside the raster).
        """
        xy = xy.astype(np.float32, copy=False)
        # cv2.remap takes float32 maps only; under numpy 2's promotion rules a numpy float64
        # scalar would turn the maps into float64, so the arithmetic stays in float32.
        col = xy[..., 0] * np.float32(1 / MAP_RESOLUTION) - np.float32(0.5)
        row = np.float32(self.shape[0] - 0.5) - xy[..., 1] * np.float32(1 / MAP_RESOLUTION)
        out = cv2.remap(self.albedo, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=GRASS).astype(np.float32)
        noise = cv2.remap(self.noise, col % _NOISE_TILE, row % _NOISE_TILE, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_WRAP)
        return out + noise[..., None]

    def write_mask(self, path) -> None:
        """Write the drivable-surface mask as a PNG (the devkit's map mask format)."""
        if not cv2.imwrite(str(path), self.mask):
            raise OSError(f"could not write map mask {path}")
