"""The body's free space: a 2 cm footprint grid of the obstacles with a distance transform.

The agent is a vertical cylinder, so collision reduces to 2-D: a cylinder of radius ``r`` at
``xy`` is free when the distance from ``xy`` to the nearest obstacle footprint exceeds ``r``.
Footprints are the parts of obstacles between ``z_min`` and ``z_max`` (just above the floor and
about head height), rasterised onto a grid; the Euclidean distance transform of that grid
answers :meth:`FreeSpace.clearance` for thousands of points at once. Leaving the floor polygon
counts as hitting an obstacle.

Shortest paths (for SPL and the geodesic distance in ``info``) run Dijkstra on a coarser grid
(``path_resolution``, 6 cm by default) with 8-connected moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import MultiPolygon, Polygon, box
from shapely.ops import unary_union

from .dimensions import GRID_RESOLUTION

Z_MIN = 0.02  # m; faces lower than this are floor, not obstacle
Z_MAX = 1.9  # m; what is higher than this does not block the body


# Cells tried around a query point, nearest first (the hop to a farther one is longer anyway).
_NEIGHBOURHOOD = sorted(
    ((dj, di) for dj in range(-2, 3) for di in range(-2, 3)), key=lambda c: c[0] ** 2 + c[1] ** 2
)


@dataclass(frozen=True)
class GeodesicField:
    """Shortest-path distances (m) to one goal over the free space, on the path grid.

    ``distance[i, j]`` is the length of the shortest 8-connected path from the centre of cell
    ``(i, j)`` (row = y, column = x) to the goal; ``inf`` where the goal cannot be reached.
    """

    goal: np.ndarray
    radius: float
    origin: np.ndarray  # xy of the centre of cell (0, 0)
    resolution: float
    distance: np.ndarray

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        """Geodesic distance ``[N]`` from points ``xy[N, 2]`` to the goal (inf if unreachable).

        A point is joined to the best path-grid cell around it (within two cells) by a straight
        hop: a body that fits at a point close to furniture may sit in a cell whose centre does
        not fit it, and that cell alone would say "unreachable".
        """
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        base = np.rint((xy - self.origin) / self.resolution).astype(int)  # [N, 2] as (j, i)
        h, w = self.distance.shape
        out = np.full(len(xy), np.inf)
        for dj, di in _NEIGHBOURHOOD:
            j, i = base[:, 0] + dj, base[:, 1] + di
            inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
            centre = self.origin + np.column_stack([j, i]) * self.resolution
            d = np.full(len(xy), np.inf)
            d[inside] = self.distance[i[inside], j[inside]]
            np.minimum(out, d + np.linalg.norm(xy - centre, axis=1), out=out)
        return out

    def at(self, x: float, y: float) -> float:
        """``self([[x, y]])[0]`` without the array overhead, for a per-step query."""
        j0 = round((x - self.origin[0]) / self.resolution)
        i0 = round((y - self.origin[1]) / self.resolution)
        h, w = self.distance.shape
        best = math.inf
        for dj, di in _NEIGHBOURHOOD:
            i, j = i0 + di, j0 + dj
            if 0 <= i < h and 0 <= j < w:
                cx = self.origin[0] + j * self.resolution
                cy = self.origin[1] + i * self.resolution
                best = min(best, float(self.distance[i, j]) + math.hypot(x - cx, y - cy))
        return best


class FreeSpace:
    """Occupancy grid of obstacle footprints over a floor, with clearance and shortest paths.

    Args:
        floor: the walkable floor polygon (XY, metres); outside it counts as occupied.
        footprints: obstacle footprints in XY (polygons), e.g. the boxes of furniture.
        points: extra occupied XY points ``[N, 2]`` (e.g. samples of a scanned mesh).
        resolution: grid cell size (m).
        path_resolution: cell size of the shortest-path grid (m), a multiple of ``resolution``
            is not required.
    """

    def __init__(
        self,
        floor: Polygon,
        footprints: list[Polygon] | None = None,
        points: np.ndarray | None = None,
        resolution: float = GRID_RESOLUTION,
        path_resolution: float = 0.06,
    ) -> None:
        self.floor = floor
        self.resolution = float(resolution)
        self.path_resolution = float(path_resolution)
        xmin, ymin, xmax, ymax = floor.bounds
        pad = 2 * self.resolution
        self.origin = np.array([xmin - pad, ymin - pad])  # centre of cell (0, 0)
        w = int(np.ceil((xmax - xmin + 2 * pad) / self.resolution)) + 1
        h = int(np.ceil((ymax - ymin + 2 * pad) / self.resolution)) + 1
        # A cell is occupied when its square touches an obstacle: grow shapes by half a cell.
        half = 0.5 * self.resolution
        blocked = [p.buffer(half, join_style=2) for p in (footprints or []) if not p.is_empty]
        outside = box(xmin - 1, ymin - 1, xmax + 1, ymax + 1).difference(
            floor.buffer(-half, join_style=2)
        )
        self.occupied = rasterise(unary_union([outside, *blocked]), self.origin, (h, w), resolution)
        if points is not None and len(points):
            self._mark_points(np.asarray(points, dtype=float)[:, :2])
        # Distance from each free cell centre to the nearest occupied cell centre, in metres,
        # minus the half cell by which the obstacles were grown.
        edt = ndimage.distance_transform_edt(~self.occupied) * self.resolution
        self.distance = np.maximum(edt - half, 0.0).astype(np.float32)
        self._flat = self.distance.astype(np.float64).ravel()  # float64: no casts per query
        self._inv_res = 1.0 / self.resolution
        self._regions: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._graphs: dict[float, tuple[csr_matrix, np.ndarray, np.ndarray]] = {}
        self._fields: dict[tuple, GeodesicField] = {}

    # ------------------------------------------------------------------ construction helpers

    @classmethod
    def from_obstacles(
        cls,
        floor: Polygon,
        obstacles: list,
        z_min: float = Z_MIN,
        z_max: float = Z_MAX,
        resolution: float = 0.02,
        path_resolution: float = 0.06,
    ) -> FreeSpace:
        """Build from obstacle meshes, one part at a time.

        A convex part (a box) whose height range meets ``[z_min, z_max]`` blocks the convex
        hull of its vertices in XY. Any other part (a scanned or imported mesh) is marked by
        :func:`mesh_footprint`. Turning sections of a mesh of overlapping boxes into polygons
        fails in trimesh, so only raw section segments are used, never polygons.
        """
        footprints, points = [], []
        for part in obstacles:
            zlo, zhi = part.bounds[:, 2]
            if zhi < z_min or zlo > z_max or len(part.faces) == 0:
                continue
            if _is_axis_aligned_box(part):  # the procedural home: exact and cheap
                (x0, y0), (x1, y1) = part.bounds[:, :2]
                footprints.append(box(x0, y0, x1, y1))
                continue
            if len(part.vertices) <= 64 and part.is_convex:
                hull = shapely.MultiPoint(part.vertices[:, :2]).convex_hull
                if hull.geom_type == "Polygon":
                    footprints.append(hull)
                    continue
            pts, flats = mesh_footprint(part, z_min, z_max, resolution)
            points.append(pts)
            footprints.extend(flats)
        pts = np.vstack(points) if points else None
        return cls(floor, footprints, pts, resolution, path_resolution)

    def _mark_points(self, xy: np.ndarray) -> None:
        ij = np.rint((xy - self.origin) / self.resolution).astype(int)[:, ::-1]
        h, w = self.occupied.shape
        keep = (ij[:, 0] >= 0) & (ij[:, 0] < h) & (ij[:, 1] >= 0) & (ij[:, 1] < w)
        self.occupied[ij[keep, 0], ij[keep, 1]] = True

    # ------------------------------------------------------------------ queries

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape ``(rows, columns)``; rows run along y."""
        return self.occupied.shape

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Distance ``[N]`` (m) from points ``xy[N, 2]`` to the nearest footprint; 0 off the grid.

        Bilinear interpolation of the distance transform, so it is continuous in ``xy``; about
        0.1 us a point for large batches (``egoseek bench scene``).
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        f = (xy - self.origin) * self._inv_res  # fractional (column, row)
        c = np.floor(f)
        t = f - c
        c = c.astype(np.intp)
        h, w = self.distance.shape
        col, row = c[:, 0], c[:, 1]
        inside = (col >= 0) & (col < w - 1) & (row >= 0) & (row < h - 1)
        everywhere = bool(inside.all())
        idx = row * w + col if everywhere else np.where(inside, row * w + col, 0)
        d = self._flat
        d00, d01 = d[idx], d[idx + 1]
        d10, d11 = d[idx + w], d[idx + w + 1]
        tx, ty = t[:, 0], t[:, 1]
        lower = d00 + tx * (d01 - d00)
        upper = d10 + tx * (d11 - d10)
        out = lower + ty * (upper - lower)
        return out if everywhere else np.where(inside, out, 0.0)

    def is_free(self, xy: np.ndarray, radius: float) -> np.ndarray:
        """``bool[N]``: a cylinder of ``radius`` at each point touches no obstacle."""
        return self.clearance(xy) > radius

    def region(self, radius: float) -> np.ndarray:
        """``bool[H, W]``: cells of the largest connected region where the body fits."""
        return self._region(radius)[0]

    def _region(self, radius: float) -> tuple[np.ndarray, np.ndarray]:
        key = round(float(radius), 4)
        if key not in self._regions:
            fits = self.distance > radius
            labels, n = ndimage.label(fits)  # 4-connected: no squeezing through corners
            if n == 0:
                raise ValueError(
                    f"no free space for a body of radius {radius} m: every floor cell is "
                    "closer than that to an obstacle"
                )
            sizes = np.bincount(labels.ravel())
            sizes[0] = 0
            main = labels == int(np.argmax(sizes))
            self._regions[key] = (main, np.argwhere(main))
        return self._regions[key]

    def connected_components(self, radius: float) -> int:
        """Number of separate regions (of at least 0.25 m2) where a body of ``radius`` fits."""
        labels, n = ndimage.label(self.distance > radius)
        sizes = np.bincount(labels.ravel())[1:] * self.resolution**2
        return int(np.sum(sizes >= 0.25))

    def free_area(self, radius: float) -> float:
        """Area (m2) of the main region for a body of ``radius``."""
        return float(self.region(radius).sum() * self.resolution**2)

    def in_main_region(self, xy: np.ndarray, radius: float) -> np.ndarray:
        """``bool[N]``: the points lie in the main connected region for ``radius``."""
        main = self.region(radius)
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        ij = np.rint((xy - self.origin) / self.resolution).astype(int)[:, ::-1]
        h, w = main.shape
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < h) & (ij[:, 1] >= 0) & (ij[:, 1] < w)
        out = np.zeros(len(xy), bool)
        out[ok] = main[ij[ok, 0], ij[ok, 1]]
        return out & self.is_free(xy, radius)

    def sample_free(self, rng: np.random.Generator, radius: float, n: int = 1) -> np.ndarray:
        """``[n, 2]`` uniform random points of the main region where a body of ``radius`` fits."""
        cells = self._region(radius)[1]
        out = np.empty((0, 2))
        while len(out) < n:
            k = 2 * (n - len(out)) + 8
            pick = cells[rng.integers(0, len(cells), size=k)]
            jitter = rng.uniform(-0.5, 0.5, size=(k, 2)) * self.resolution
            xy = self.origin + pick[:, ::-1] * self.resolution + jitter
            out = np.vstack([out, xy[self.is_free(xy, radius)]])
        return out[:n]

    # ------------------------------------------------------------------ shortest paths

    def geodesic(self, start_xy: np.ndarray, goal_xy: np.ndarray, radius: float) -> float:
        """Shortest-path length (m) from ``start_xy`` to ``goal_xy`` for a body of ``radius``.

        See :meth:`geodesic_field` for how a goal inside an obstacle footprint is reached.
        """
        return float(self.geodesic_field(goal_xy, radius)(np.asarray(start_xy)[:2])[0])

    def geodesic_field(
        self, goal_xy: np.ndarray, radius: float, reach: float = 1.0
    ) -> GeodesicField:
        """Distances from every path-grid cell to ``goal_xy`` (cached per goal and radius).

        A target usually sits on furniture, inside an obstacle footprint, so the path ends with
        a straight segment from any free cell within ``reach`` metres of the goal (grown until
        one is found): the distance is ``min(path to that cell + |cell - goal|)``.
        """
        goal = np.asarray(goal_xy, dtype=float)[:2]
        key = (round(goal[0], 3), round(goal[1], 3), round(float(radius), 4), reach)
        if key in self._fields:
            return self._fields[key]
        graph, centres, index = self._path_graph(radius)
        d = np.linalg.norm(centres - goal, axis=1)
        near = np.flatnonzero(d <= reach)
        while len(near) == 0:
            reach *= 2
            near = np.flatnonzero(d <= reach)
            if reach > 1e3:
                raise ValueError("the path grid is empty: no free space for this radius")
        # A virtual source node (the goal) joined to the near cells by their straight distance.
        n = graph.shape[0]
        rows = np.concatenate([graph.tocoo().row, np.full(len(near), n), near])
        cols = np.concatenate([graph.tocoo().col, near, np.full(len(near), n)])
        vals = np.concatenate([graph.tocoo().data, d[near], d[near]])
        full = csr_matrix((vals, (rows, cols)), shape=(n + 1, n + 1))
        dist = dijkstra(full, directed=False, indices=n)[:n]
        grid = np.full(index.shape, np.inf)
        grid[index >= 0] = dist[index[index >= 0]]
        origin = self._path_origin()
        field = GeodesicField(goal, float(radius), origin, self.path_resolution, grid)
        if len(self._fields) > 256:
            self._fields.clear()
        self._fields[key] = field
        return field

    def _path_origin(self) -> np.ndarray:
        return self.origin + 0.5 * self.path_resolution

    def _path_graph(self, radius: float) -> tuple[csr_matrix, np.ndarray, np.ndarray]:
        """8-connected graph of path-grid cells whose centre fits the body in the main region."""
        key = round(float(radius), 4)
        if key in self._graphs:
            return self._graphs[key]
        h, w = self.occupied.shape
        ext = np.array([w, h]) * self.resolution
        pw, ph = (ext // self.path_resolution).astype(int)
        origin = self._path_origin()
        jj, ii = np.meshgrid(np.arange(pw), np.arange(ph))
        centres = origin + np.column_stack([jj.ravel(), ii.ravel()]) * self.path_resolution
        ok = self.in_main_region(centres, radius).reshape(ph, pw)
        index = np.full((ph, pw), -1, dtype=np.int64)
        index[ok] = np.arange(int(ok.sum()))
        rows, cols, vals = [], [], []
        for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
            a = index[max(0, -di) : ph - max(0, di), max(0, -dj) : pw - max(0, dj)]
            b = index[max(0, di) : ph + min(0, di) or None, max(0, dj) : pw + min(0, dj) or None]
            both = (a >= 0) & (b >= 0)
            if di and dj:  # a diagonal move must not cut a blocked corner
                c1 = index[max(0, di) : ph + min(0, di) or None, max(0, -dj) : pw - max(0, dj)]
                c2 = index[max(0, -di) : ph - max(0, di), max(0, dj) : pw + min(0, dj) or None]
                both &= (c1 >= 0) & (c2 >= 0)
            rows.append(a[both])
            cols.append(b[both])
            vals.append(np.full(int(both.sum()), np.hypot(di, dj) * self.path_resolution))
        n = int(ok.sum())
        graph = coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        ).tocsr()
        self._graphs[key] = (graph, centres[ok.ravel()], index)
        return self._graphs[key]


def _is_axis_aligned_box(mesh) -> bool:
    """Eight vertices, each coordinate taking only its two extreme values."""
    v = np.asarray(mesh.vertices)
    if len(v) != 8:
        return False
    lo, hi = v.min(axis=0), v.max(axis=0)
    return bool(np.all(np.isclose(v, lo) | np.isclose(v, hi)))


def rasterise(shape, origin: np.ndarray, grid: tuple[int, int], resolution: float) -> np.ndarray:
    """``bool[H, W]``: cell centres inside ``shape`` (a shapely geometry)."""
    h, w = grid
    out = np.zeros((h, w), bool)
    geoms = shape.geoms if isinstance(shape, MultiPolygon) else [shape]
    for g in geoms:
        if g.is_empty:
            continue
        xmin, ymin, xmax, ymax = g.bounds
        j0, i0 = np.floor((np.array([xmin, ymin]) - origin) / resolution).astype(int)
        j1, i1 = np.ceil((np.array([xmax, ymax]) - origin) / resolution).astype(int)
        j0, i0, j1, i1 = max(j0, 0), max(i0, 0), min(j1, w - 1), min(i1, h - 1)
        if j1 < j0 or i1 < i0:
            continue
        jj, ii = np.meshgrid(np.arange(j0, j1 + 1), np.arange(i0, i1 + 1))
        x = origin[0] + jj * resolution
        y = origin[1] + ii * resolution
        out[i0 : i1 + 1, j0 : j1 + 1] |= shapely.contains_xy(g, x, y)
    return out


def mesh_footprint(
    mesh, z_min: float = Z_MIN, z_max: float = Z_MAX, resolution: float = 0.02
) -> tuple[np.ndarray, list[Polygon]]:
    """What ``mesh`` blocks between ``z_min`` and ``z_max``: XY points ``[M, 2]`` and polygons.

    Walls and other steep faces give points: the segments of horizontal sections every 2.5
    cells, sampled every half cell. Flatter faces (table tops, shelves) meeting the band give
    their XY projections as polygons (a sloped face is taken whole: conservative). A closed
    object is so marked by its outline, which is all the clearance of a point outside it needs.
    """
    import trimesh

    spacing = 0.45 * resolution
    points = []
    for h in np.arange(z_min + 0.01, z_max, 2.5 * resolution):
        seg = trimesh.intersections.mesh_plane(mesh, [0, 0, 1], [0, 0, h])
        if len(seg):
            points.append(_segment_points(seg[:, :, :2], spacing))
    nz = np.abs(mesh.face_normals[:, 2])
    tri = mesh.triangles[nz > 0.2]
    zlo, zhi = tri[:, :, 2].min(axis=1), tri[:, :, 2].max(axis=1)
    tri = tri[(zhi >= z_min) & (zlo <= z_max)]
    polygons = []
    if len(tri):
        flat = shapely.union_all(shapely.polygons(tri[:, :, :2]))
        polygons = list(getattr(flat, "geoms", [flat]))
    pts = np.vstack(points) if points else np.zeros((0, 2))
    return pts, [g for g in polygons if g.geom_type == "Polygon" and not g.is_empty]


def _segment_points(seg: np.ndarray, spacing: float) -> np.ndarray:
    """Points along segments ``[N, 2, 2]`` no farther apart than ``spacing``."""
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    k = np.maximum(1, np.ceil(length / spacing)).astype(int)
    idx = np.repeat(np.arange(len(seg)), k + 1)
    start = np.repeat(np.cumsum(k + 1) - (k + 1), k + 1)
    t = (np.arange(idx.size) - start) / np.repeat(k, k + 1)  # 0, 1/k, ..., 1 per segment
    return seg[idx, 0] + t[:, None] * (seg[idx, 1] - seg[idx, 0])
