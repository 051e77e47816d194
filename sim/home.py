"""Procedurally generated homes like the paper's Figure 4, one per seed.

The flat is a rectangle split in two by a wall with a doorway: on one side a bedroom joined to a
bathroom (through a second doorway), on the other an open kitchen and a living area separated by
a countertop (an island with an open shelf on its living side). Furniture stands against the
walls: counters with wall-mounted open cabinets, a fridge, a sofa, coffee and dining tables, a TV
stand, bookshelves, a bed with nightstands, a wardrobe, a desk, a vanity, a bathtub, a toilet,
and a partial wall. Every piece is built from axis-aligned boxes (``trimesh.creation.box``), so
a home has about a thousand triangles and the free space is exact up to the grid.

A seed fixes everything: sizes, door positions, which optional furniture appears, where it
stands, and a final mirror/transpose of the whole plan. A layout that fails a check (the free
space must be one connected region reaching every room, and every room must keep its placement
surfaces) is redrawn from the same random stream, so the result is still a function of the seed.

Seeds 0-999 are for training; every other seed is held out (:func:`seed_split`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import shapely
import trimesh
from shapely import affinity
from shapely.geometry import Polygon
from shapely.geometry import box as rect

from egoseek.sim import furniture as fur
from egoseek.sim.dimensions import SCENE_RADIUS
from egoseek.sim.furniture import Piece
from egoseek.sim.occupancy import FreeSpace, rasterise
from egoseek.sim.scene import Room, Scene, Surface, reachable_surfaces

TRAIN_SEEDS = range(0, 1000)
WALL_HEIGHT = 2.5  # m
WALL_THICKNESS = 0.1  # m
DOOR_WIDTH = (0.9, 1.1)  # m
MAX_ATTEMPTS = 40


def seed_split(seed: int) -> str:
    """``"train"`` for seeds 0-999, ``"test"`` for every other seed (held out)."""
    return "train" if int(seed) in TRAIN_SEEDS else "test"


def is_training_seed(seed: int) -> bool:
    """Seeds 0-999 are for training; every other seed is held out for evaluation."""
    return seed_split(seed) == "train"


def make_home(seed: int = 0) -> Scene:
    """The home for ``seed`` (deterministic: the same seed gives the same mesh and surfaces)."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x6E0])
    problems = []
    for _ in range(MAX_ATTEMPTS):
        plan = _draw_plan(rng)
        scene, problem = _build(plan, f"home-{seed}", int(seed))
        if problem is None:
            return scene
        problems.append(problem)
    raise RuntimeError(f"seed {seed}: no valid layout in {MAX_ATTEMPTS} tries: {problems[-1]}")


# ---------------------------------------------------------------------------- the plan


class _Plan:
    """Boxes, surfaces, rooms and keep-out zones of one candidate layout."""

    def __init__(self, width: float, depth: float) -> None:
        self.width, self.depth = width, depth
        self.boxes: list[tuple[np.ndarray, np.ndarray, str]] = []  # (lo, hi, label)
        self.surfaces: list[Surface] = []
        self.rooms: list[Room] = []
        self.keepout: list[Polygon] = []  # door approaches and passages: no furniture
        self.footprints: list[Polygon] = []  # furniture placed so far

    def wall(self, x0: float, y0: float, x1: float, y1: float, z0=0.0, z1=WALL_HEIGHT) -> None:
        self.boxes.append((np.array([x0, y0, z0]), np.array([x1, y1, z1]), "wall"))

    def fits(self, footprint: Polygon, room: Polygon) -> bool:
        if not room.buffer(1e-6).contains(footprint):
            return False
        others = [*self.keepout, *self.footprints]
        if not others:
            return True
        overlap = shapely.area(shapely.intersection(footprint, others))
        return bool(np.all(overlap < 1e-8))  # touching is fine, overlapping is not

    def add(self, piece: Piece, place: Callable[[np.ndarray], np.ndarray], label: str) -> None:
        """Add a piece, mapping its local XY by ``place`` (a rotation and a shift)."""
        for lo, hi in piece.boxes:
            corners = place(np.array([lo[:2], hi[:2]]))
            xy_lo, xy_hi = corners.min(axis=0), corners.max(axis=0)
            self.boxes.append((np.r_[xy_lo, lo[2]], np.r_[xy_hi, hi[2]], label))
        for s in piece.surfaces:
            ring = place(np.asarray(s.polygon.exterior.coords))
            self.surfaces.append(
                Surface(Polygon(ring), s.z, s.kind, s.low_cabinet, f"{label}: {s.name}")
            )
        self.footprints.append(Polygon(place(np.asarray(piece.footprint.exterior.coords))))

    def against_wall(
        self, rng: np.random.Generator, piece: Piece, room: Polygon, side: str, label: str
    ) -> bool:
        """Put ``piece`` with its back to wall ``side`` (N, S, E, W) of ``room``; False if full."""
        x0, y0, x1, y1 = room.bounds
        w, d = piece.width, piece.depth
        span = (x1 - x0) if side in "NS" else (y1 - y0)
        if span < w:
            return False
        for _ in range(12):
            s = rng.uniform(0, span - w)
            place = _wall_frame(side, (x0, y0, x1, y1), s, w, d)
            foot = Polygon(place(np.asarray(piece.footprint.exterior.coords)))
            if self.fits(foot, room):
                self.add(piece, place, label)
                return True
        return False

    def free_standing(
        self, rng: np.random.Generator, piece: Piece, region: Polygon, label: str
    ) -> bool:
        """Put ``piece`` anywhere in ``region`` (random 90-degree turn); False if it does not fit."""
        x0, y0, x1, y1 = region.bounds
        for _ in range(16):
            k = int(rng.integers(4))
            w, d = (piece.width, piece.depth) if k % 2 == 0 else (piece.depth, piece.width)
            if x1 - x0 < w or y1 - y0 < d:
                continue
            cx, cy = rng.uniform(x0 + w / 2, x1 - w / 2), rng.uniform(y0 + d / 2, y1 - d / 2)
            place = _turn_frame(k, piece.width, piece.depth, cx, cy)
            foot = Polygon(place(np.asarray(piece.footprint.exterior.coords)))
            if self.fits(foot, region):
                self.add(piece, place, label)
                return True
        return False


def _wall_frame(side: str, room, s: float, w: float, d: float):
    """Local (x along the wall, y toward it; back at y = d) to world, for wall ``side``."""
    x0, y0, x1, y1 = room
    if side == "N":  # back on y = y1, front faces -y
        return lambda p: p + (x0 + s, y1 - d)
    if side == "S":  # back on y = y0, front faces +y
        return lambda p: np.column_stack([x0 + s + w - p[:, 0], y0 + d - p[:, 1]])
    if side == "E":  # back on x = x1, front faces -x
        return lambda p: np.column_stack([x1 - d + p[:, 1], y0 + s + w - p[:, 0]])
    if side == "W":  # back on x = x0, front faces +x
        return lambda p: np.column_stack([x0 + d - p[:, 1], y0 + s + p[:, 0]])
    raise ValueError(side)


def _turn_frame(k: int, w: float, d: float, cx: float, cy: float):
    """Local to world: turn by ``k`` quarter turns about the piece's centre, centre at (cx, cy)."""
    c, s = np.round(np.cos(k * np.pi / 2)), np.round(np.sin(k * np.pi / 2))
    rot = np.array([[c, -s], [s, c]])
    return lambda p: (p - (w / 2, d / 2)) @ rot.T + (cx, cy)


# ---------------------------------------------------------------------------- drawing a layout


def _draw_plan(rng: np.random.Generator) -> _Plan:
    """Random sizes, walls with doorways, then furniture room by room."""
    width, depth = rng.uniform(9.0, 11.5), rng.uniform(7.0, 8.5)
    plan = _Plan(width, depth)
    t, h = WALL_THICKNESS, WALL_THICKNESS / 2
    xs = rng.uniform(0.36, 0.44) * width  # the wall between the private and the open part
    yb = rng.uniform(0.38, 0.46) * depth  # the wall between bathroom and bedroom
    for x0, y0, x1, y1 in ((-t, -t, width + t, 0), (-t, depth, width + t, depth + t)):
        plan.wall(x0, y0, x1, y1)
    plan.wall(-t, 0, 0, depth)
    plan.wall(width, 0, width + t, depth)
    # Bedroom door in the dividing wall; bathroom door in the bedroom-bathroom wall.
    dw = rng.uniform(*DOOR_WIDTH)
    d0 = rng.uniform(yb + 0.4, depth - 0.4 - dw)
    _wall_with_door(plan, "x", xs, 0.0, depth, d0, dw)
    dw2 = rng.uniform(*DOOR_WIDTH)
    b0 = rng.uniform(0.4, xs - 0.4 - dw2)
    _wall_with_door(plan, "y", yb, 0.0, xs - h, b0, dw2)

    bath = rect(0, 0, xs - h, yb - h)
    bed = rect(0, yb + h, xs - h, depth)
    # The island splits the open part: kitchen behind it (north), living area in front.
    counter_depth = 0.6
    aisle = rng.uniform(1.05, 1.35)
    island_d = rng.uniform(0.6, 0.9)
    island_top = depth - counter_depth - aisle
    island_y0 = island_top - island_d
    kitchen = rect(xs + h, island_y0, width, depth)
    living = rect(xs + h, 0, width, island_y0)
    plan.rooms = [Room("bathroom", bath), Room("bedroom", bed)]
    plan.rooms += [Room("kitchen", kitchen), Room("living", living)]

    _kitchen(plan, rng, kitchen, xs + h, island_y0, island_top, island_d)
    _living(plan, rng, living)
    _bedroom(plan, rng, bed)
    _bathroom(plan, rng, bath)
    return _transform(plan, rng)


def _wall_with_door(plan: _Plan, axis: str, at: float, a0: float, a1: float, d0, dw) -> None:
    """A full-height wall along ``axis`` at ``at`` from ``a0`` to ``a1`` with a doorway.

    The doorway spans ``[d0, d0 + dw]``; a lintel closes it above 2.05 m. Furniture is kept
    0.9 m away on both sides of the opening.
    """
    h = WALL_THICKNESS / 2
    segments = ((a0, d0, 0.0, WALL_HEIGHT), (d0 + dw, a1, 0.0, WALL_HEIGHT))
    for lo, hi, z0, z1 in (*segments, (d0, d0 + dw, 2.05, WALL_HEIGHT)):
        if axis == "x":
            plan.wall(at - h, lo, at + h, hi, z0, z1)
        else:
            plan.wall(lo, at - h, hi, at + h, z0, z1)
    if axis == "x":
        plan.keepout.append(rect(at - 0.9, d0 - 0.1, at + 0.9, d0 + dw + 0.1))
    else:
        plan.keepout.append(rect(d0 - 0.1, at - 0.9, d0 + dw + 0.1, at + 0.9))


def _kitchen(plan, rng, room, x0, island_y0, island_top, island_d) -> None:
    x1, y1 = room.bounds[2], room.bounds[3]
    # Counter along the back wall, wall cabinets above it, a fridge at one end.
    fridge = rng.random() < 0.7
    cx0, cx1 = x0 + rng.uniform(0.0, 0.6), x1 - (0.75 if fridge else rng.uniform(0.0, 0.4))
    counter = fur.counter(cx1 - cx0, 0.6)
    plan.add(counter, lambda p: p + (cx0, y1 - 0.6), "kitchen counter")
    n_cab = int(rng.integers(1, 3))
    cab_w = min(rng.uniform(0.8, 1.4), (cx1 - cx0) / n_cab - 0.1)
    for i in range(n_cab):
        left = cx0 + (i + 0.5) * (cx1 - cx0) / n_cab - cab_w / 2
        cab = fur.wall_cabinet(cab_w, 0.35, rng.uniform(1.4, 1.55))
        plan.add(cab, lambda p, left=left: p + (left, y1 - 0.35), f"wall cabinet {i + 1}")
    if fridge:
        plan.add(fur.fridge(), lambda p: p + (x1 - 0.72, y1 - 0.7), "fridge")
    # The island: gaps of at least 0.95 m to the walls at both ends keep the plan open.
    g0, g1 = rng.uniform(0.95, 1.4), rng.uniform(0.95, 1.4)
    island = fur.island(x1 - x0 - g0 - g1, island_d, shelf=rng.random() < 0.85)
    plan.add(island, lambda p: p + (x0 + g0, island_y0), "island")
    plan.keepout.append(rect(x0, island_top, x1, island_top + 0.9))  # the aisle stays open
    plan.keepout.append(rect(x0, island_y0 - 1.0, x0 + g0, island_top + 0.9))
    plan.keepout.append(rect(x1 - g1, island_y0 - 1.0, x1, island_top + 0.9))
    if rng.random() < 0.5:
        side_room = rect(x0, island_top, x1, y1 - 0.6)
        plan.against_wall(
            rng, fur.low_cabinet(rng.uniform(0.6, 1.0), 0.4), side_room, "E", "kitchen shelf"
        )


def _living(plan, rng, room) -> None:
    x0, y0, x1, y1 = room.bounds
    inner = rect(x0, y0, x1, y1 - 0.9)  # keep the walk along the island free
    sides = list("SEW")
    rng.shuffle(sides)
    sofa_side = sides[0]
    sofa = fur.sofa(rng.uniform(1.8, 2.4), 0.9)
    if plan.against_wall(rng, sofa, inner, sofa_side, "sofa") and rng.random() < 0.85:
        table = fur.table(rng.uniform(0.9, 1.2), rng.uniform(0.5, 0.65), 0.42)
        front = _front_band(plan.footprints[-1], sofa_side, 0.45, 0.75)
        plan.free_standing(rng, table, front, "coffee table")
    if rng.random() < 0.8:
        plan.against_wall(rng, fur.tv_stand(rng.uniform(1.2, 1.7)), inner, sides[1], "tv stand")
    if rng.random() < 0.7:
        shelf = fur.bookshelf(rng.uniform(0.8, 1.2), rng.uniform(1.5, 1.9), int(rng.integers(3, 6)))
        plan.against_wall(rng, shelf, inner, sides[2], "bookshelf")
    if rng.random() < 0.6:
        plan.against_wall(
            rng,
            fur.low_cabinet(rng.uniform(0.8, 1.4), 0.45),
            inner,
            str(rng.choice(sides)),
            "sideboard",
        )
    if rng.random() < 0.8:
        table = fur.table(rng.uniform(1.2, 1.6), rng.uniform(0.8, 0.95), 0.75)
        middle = rect(x0 + 1.0, y0 + 1.0, x1 - 1.0, y1 - 1.0)
        if plan.free_standing(rng, table, middle, "dining table"):
            _chairs(plan, rng, plan.footprints[-1], inner)
    if rng.random() < 0.5:
        plan.against_wall(rng, fur.armchair(), inner, str(rng.choice(sides)), "armchair")
    if rng.random() < 0.6:  # an open cabinet hung on the wall, nothing under it
        shelf = fur.wall_cabinet(rng.uniform(0.6, 1.2), 0.3, rng.uniform(1.1, 1.4))
        plan.against_wall(rng, shelf, inner, str(rng.choice(sides)), "living wall shelf")
    if rng.random() < 0.6:  # a partial wall juts into the room from the outer wall
        length = rng.uniform(0.8, 1.5)
        stub = fur.partial_wall(length, rng.random() < 0.5)
        plan.against_wall(rng, stub, inner, "S" if sofa_side != "S" else "E", "partial wall")


def _chairs(plan: _Plan, rng: np.random.Generator, table: Polygon, room: Polygon) -> None:
    """Up to one chair on each long side of a table, facing it (each with probability 0.7)."""
    x0, y0, x1, y1 = table.bounds
    cx, cy, c = (x0 + x1) / 2, (y0 + y1) / 2, 0.45
    if x1 - x0 >= y1 - y0:  # long sides face -y and +y
        slots = {
            "S": rect(cx - c / 2, y0 - c, cx + c / 2, y0),
            "N": rect(cx - c / 2, y1, cx + c / 2, y1 + c),
        }
    else:
        slots = {
            "W": rect(x0 - c, cy - c / 2, x0, cy + c / 2),
            "E": rect(x1, cy - c / 2, x1 + c, cy + c / 2),
        }
    for side, slot in slots.items():
        if rng.random() < 0.7 and room.contains(slot):
            # The slot's far edge plays the wall: the chair's back there, its seat to the table.
            plan.against_wall(rng, fur.chair(), slot, side, f"chair {side}")


def _bedroom(plan, rng, room) -> None:
    sides = list("NW")
    rng.shuffle(sides)
    bed_w = rng.uniform(1.4, 1.8)
    if plan.against_wall(rng, fur.bed(bed_w, 2.0), room, sides[0], "bed"):
        bed_fp = plan.footprints[-1]
        for k in range(int(rng.integers(1, 3))):
            nook = _beside(bed_fp, sides[0], k, 0.5, 0.45)
            if room.contains(nook):
                plan.against_wall(rng, fur.nightstand(), nook, sides[0], f"nightstand {k + 1}")
    if rng.random() < 0.7:
        plan.against_wall(rng, fur.wardrobe(rng.uniform(1.0, 1.6)), room, sides[1], "wardrobe")
    if rng.random() < 0.6:
        plan.against_wall(
            rng, fur.table(1.2, 0.6, 0.75), room, str(rng.choice(list("NSW"))), "desk"
        )
    if rng.random() < 0.6:
        plan.against_wall(
            rng, fur.wall_cabinet(rng.uniform(0.6, 1.0), 0.3, 1.3), room, sides[1], "wall shelf"
        )
    if rng.random() < 0.3:
        plan.against_wall(
            rng, fur.bookshelf(0.8, 1.6, 4), room, str(rng.choice(list("NW"))), "bedroom shelf"
        )


def _bathroom(plan, rng, room) -> None:
    sides = list("SWE")
    rng.shuffle(sides)
    plan.against_wall(rng, fur.vanity(rng.uniform(0.8, 1.2)), room, sides[0], "vanity")
    if rng.random() < 0.7:
        plan.against_wall(rng, fur.bathtub(1.6, 0.75), room, sides[1], "bathtub")
    plan.against_wall(rng, fur.toilet(), room, sides[2], "toilet")
    if rng.random() < 0.6:
        plan.against_wall(rng, fur.wall_cabinet(0.7, 0.25, 1.25), room, sides[0], "bathroom shelf")


def _front_band(footprint: Polygon, side: str, gap: float, depth: float) -> Polygon:
    """The strip in front of a piece standing against wall ``side``."""
    x0, y0, x1, y1 = footprint.bounds
    if side == "N":
        return rect(x0, y0 - gap - depth, x1, y0 - gap)
    if side == "S":
        return rect(x0, y1 + gap, x1, y1 + gap + depth)
    if side == "E":
        return rect(x0 - gap - depth, y0, x0 - gap, y1)
    return rect(x1 + gap, y0, x1 + gap + depth, y1)


def _beside(footprint: Polygon, side: str, k: int, w: float, d: float) -> Polygon:
    """A slot of ``w`` x ``d`` against wall ``side`` just left (k=0) or right (k=1) of a piece."""
    x0, y0, x1, y1 = footprint.bounds
    if side in "NS":
        ya, yb = (y1 - d, y1) if side == "N" else (y0, y0 + d)
        return (
            rect(x0 - w - 0.02, ya, x0 - 0.02, yb)
            if k == 0
            else rect(x1 + 0.02, ya, x1 + w + 0.02, yb)
        )
    xa, xb = (x1 - d, x1) if side == "E" else (x0, x0 + d)
    return (
        rect(xa, y0 - w - 0.02, xb, y0 - 0.02) if k == 0 else rect(xa, y1 + 0.02, xb, y1 + w + 0.02)
    )


def _transform(plan: _Plan, rng: np.random.Generator) -> _Plan:
    """Mirror in x and/or y and maybe transpose the whole plan, so layouts vary in orientation."""
    flip_x, flip_y, swap = rng.random(3) < 0.5
    a, e = (-1.0 if flip_x else 1.0), (-1.0 if flip_y else 1.0)
    xoff, yoff = (plan.width if flip_x else 0.0), (plan.depth if flip_y else 0.0)
    m = [a, 0.0, 0.0, e, xoff, yoff]
    if swap:
        m = [0.0, e, a, 0.0, yoff, xoff]

    def xy(p: np.ndarray) -> np.ndarray:
        return np.column_stack(
            [m[0] * p[:, 0] + m[1] * p[:, 1] + m[4], m[2] * p[:, 0] + m[3] * p[:, 1] + m[5]]
        )

    boxes = []
    for lo, hi, label in plan.boxes:
        c = xy(np.array([lo[:2], hi[:2]]))
        boxes.append((np.r_[c.min(0), lo[2]], np.r_[c.max(0), hi[2]], label))
    plan.boxes = boxes
    for s in plan.surfaces:
        s.polygon = affinity.affine_transform(s.polygon, m)
    for r in plan.rooms:
        r.polygon = affinity.affine_transform(r.polygon, m)
    if swap:
        plan.width, plan.depth = plan.depth, plan.width
    return plan


# ---------------------------------------------------------------------------- the scene


def _build(plan: _Plan, name: str, seed: int) -> tuple[Scene, str | None]:
    """Meshes, free space and checked surfaces for a plan; the second item names a failure."""
    obstacles = [_box(lo, hi) for lo, hi, _ in plan.boxes]
    floor_poly = rect(0, 0, plan.width, plan.depth)
    floor = _box(np.array([0, 0, -0.05]), np.array([plan.width, plan.depth, 0.0]))
    mesh = trimesh.util.concatenate([floor, *obstacles])
    mesh.metadata["name"] = name
    free = FreeSpace.from_obstacles(floor_poly, obstacles)
    surfaces = reachable_surfaces(plan.surfaces, free, SCENE_RADIUS)
    scene = Scene(name, seed, mesh, obstacles, surfaces, free, plan.rooms)
    if free.connected_components(SCENE_RADIUS) != 1:
        return scene, "the free space is split into separate regions"
    main = free.region(SCENE_RADIUS)
    for room in plan.rooms:
        inside = _cells_in(free, room.polygon)
        if main[inside].sum() * free.resolution**2 < 1.0:
            return scene, f"the {room.name} cannot be entered"
    if not any(s.low_cabinet for s in surfaces) or sum(not s.low_cabinet for s in surfaces) < 4:
        return scene, "too few reachable placement surfaces"
    return scene, None


def _cells_in(free: FreeSpace, poly: Polygon) -> np.ndarray:
    """``bool[H, W]``: grid cells whose centre lies in ``poly``."""
    return rasterise(poly, free.origin, free.shape, free.resolution)


def _box(lo: np.ndarray, hi: np.ndarray) -> trimesh.Trimesh:
    centre = trimesh.transformations.translation_matrix((lo + hi) / 2)
    return trimesh.creation.box(extents=hi - lo, transform=centre)
