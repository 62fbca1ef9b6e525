"""Procedural indoor scenes (warehouse aisles, hospital corridors) as plain data.

A scene is a list of axis-aligned boxes plus named landmarks, generated from (kind, seed) alone, so the
same seed always gives the same room, occupancy grid and pixels. MJCF generation (mjcf.py) and the
planner (planning.py) both read this one description, which keeps physics, rendering and planning in
agreement.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

WAREHOUSE = "warehouse"
HOSPITAL = "hospital"
SCENE_KINDS = (WAREHOUSE, HOSPITAL)

WALL_HEIGHT = 3.2
WALL_THICKNESS = 0.2

Vec3 = tuple[float, float, float]
Rgba = tuple[float, float, float, float]

COLOURS: dict[str, Rgba] = {
    "red": (0.85, 0.12, 0.12, 1.0),
    "green": (0.1, 0.7, 0.2, 1.0),
    "blue": (0.12, 0.3, 0.9, 1.0),
    "yellow": (0.95, 0.85, 0.1, 1.0),
    "orange": (0.95, 0.5, 0.1, 1.0),
    "purple": (0.55, 0.2, 0.75, 1.0),
}


@dataclass(frozen=True)
class Box:
    """One axis-aligned box geom. `solid` boxes collide and block the planner; others are decoration."""

    name: str
    kind: str
    center: Vec3
    half: Vec3
    rgba: Rgba = (0.7, 0.7, 0.7, 1.0)
    material: str | None = None
    solid: bool = True
    small: bool = False  # a movable-size obstacle (pallet, chair, cart) that obstacle tasks go around

    @property
    def footprint(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) on the floor."""
        (x, y, _), (hx, hy, _) = self.center, self.half
        return (x - hx, x + hx, y - hy, y + hy)

    @property
    def top(self) -> float:
        return self.center[2] + self.half[2]


@dataclass(frozen=True)
class Landmark:
    """Something an instruction can name ("the table"); `position` is its centre on the floor."""

    name: str
    kind: str  # table | shelf | door | chair | corridor_end | marker | pallet | cart | bed | window
    phrase: str  # how instructions refer to it, e.g. "the red marker"
    position: tuple[float, float]


@dataclass(frozen=True)
class SceneSpec:
    """A whole room: bounds, boxes, landmarks and ceiling lights."""

    kind: str
    seed: int
    bounds: tuple[float, float, float, float]  # (xmin, xmax, ymin, ymax) of the walled interior
    boxes: tuple[Box, ...]
    landmarks: tuple[Landmark, ...]
    lights: tuple[Vec3, ...]
    floor_material: str
    wall_material: str
    extras: dict[str, float] = field(default_factory=dict)  # layout numbers (aisle width, ...)

    def landmark(self, name: str) -> Landmark:
        for lm in self.landmarks:
            if lm.name == name:
                return lm
        raise KeyError(name)

    @property
    def solid_boxes(self) -> tuple[Box, ...]:
        return tuple(b for b in self.boxes if b.solid)


def generate_scene(kind: str, seed: int) -> SceneSpec:
    """Build the scene of `kind` for `seed` (deterministic)."""
    rng = np.random.default_rng([seed, SCENE_KINDS.index(kind) if kind in SCENE_KINDS else 99])
    if kind == WAREHOUSE:
        return _warehouse(seed, rng)
    if kind == HOSPITAL:
        return _hospital(seed, rng)
    raise ValueError(f"Unknown scene kind {kind!r}; known: {SCENE_KINDS}")


def scene_kind_for_seed(seed: int) -> str:
    """Alternate the two kinds over seeds so every suite sees both."""
    return SCENE_KINDS[seed % 2]


# ----------------------------------------------------------------------------------------------------
# Shared pieces


def _outer_walls(xmin: float, xmax: float, ymin: float, ymax: float, material: str) -> list[Box]:
    t, h = WALL_THICKNESS / 2, WALL_HEIGHT / 2
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    hx, hy = (xmax - xmin) / 2 + 2 * t, (ymax - ymin) / 2 + 2 * t
    return [
        Box("wall_south", "wall", (cx, ymin - t, h), (hx, t, h), material=material),
        Box("wall_north", "wall", (cx, ymax + t, h), (hx, t, h), material=material),
        Box("wall_west", "wall", (xmin - t, cy, h), (t, hy, h), material=material),
        Box("wall_east", "wall", (xmax + t, cy, h), (t, hy, h), material=material),
    ]


def _marker(name: str, colour: str, x: float, y: float) -> tuple[Box, Landmark]:
    """A coloured floor pad: visible from afar, drivable over (not solid)."""
    box = Box(name, "marker", (x, y, 0.006), (0.35, 0.35, 0.005), COLOURS[colour], solid=False)
    return box, Landmark(name, "marker", f"the {colour} marker", (x, y))


def _overlaps(fp: tuple[float, float, float, float], boxes: list[Box], margin: float) -> bool:
    x0, x1, y0, y1 = fp
    for b in boxes:
        bx0, bx1, by0, by1 = b.footprint
        if x0 < bx1 + margin and x1 > bx0 - margin and y0 < by1 + margin and y1 > by0 - margin:
            return True
    return False


def _place_markers(
    rng: np.random.Generator,
    boxes: list[Box],
    regions: list[tuple[float, float, float, float]],
    count: int,
) -> tuple[list[Box], list[Landmark]]:
    """Drop `count` differently coloured pads into free parts of the given floor regions."""
    colours = list(rng.permutation(["red", "green", "blue", "yellow", "purple"]))[:count]
    out_boxes: list[Box] = []
    out_lms: list[Landmark] = []
    for colour in colours:
        for _ in range(200):
            x0, x1, y0, y1 = regions[int(rng.integers(len(regions)))]
            x, y = float(rng.uniform(x0 + 0.5, x1 - 0.5)), float(rng.uniform(y0 + 0.5, y1 - 0.5))
            fp = (x - 0.35, x + 0.35, y - 0.35, y + 0.35)
            solid = [b for b in boxes if b.solid]
            if not _overlaps(fp, solid, 0.55) and not _overlaps(fp, out_boxes, 1.5):
                box, lm = _marker(f"marker_{colour}", colour, x, y)
                out_boxes.append(box)
                out_lms.append(lm)
                break
    return out_boxes, out_lms


def _table(name: str, x: float, y: float, hx: float, hy: float, material: str) -> list[Box]:
    """A table: top plus four legs, one solid proxy for the planner and contacts."""
    top_z, leg = 0.76, 0.03
    parts = [Box(f"{name}_top", "table", (x, y, top_z), (hx, hy, 0.02), material=material, solid=False)]
    for i, (sx, sy) in enumerate(((-1, -1), (-1, 1), (1, -1), (1, 1))):
        lx, ly = x + sx * (hx - 0.05), y + sy * (hy - 0.05)
        parts.append(Box(f"{name}_leg{i}", "table", (lx, ly, top_z / 2), (leg, leg, top_z / 2), (0.3, 0.3, 0.32, 1), solid=False))
    parts.append(Box(f"{name}_solid", "table", (x, y, top_z / 2 + 0.01), (hx, hy, top_z / 2 + 0.01), solid=True, small=True, material="proxy"))
    return parts


def _chair(name: str, x: float, y: float, facing: str, rgba: Rgba) -> list[Box]:
    """A chair: seat, backrest on the side opposite `facing` ("+x", "-x", "+y", "-y")."""
    s = 0.24
    parts = [Box(f"{name}_seat", "chair", (x, y, 0.45), (s, s, 0.03), rgba, solid=False)]
    off = {"+x": (-s, 0), "-x": (s, 0), "+y": (0, -s), "-y": (0, s)}[facing]
    bh = (0.03, s, 0.22) if facing in ("+x", "-x") else (s, 0.03, 0.22)
    parts.append(Box(f"{name}_back", "chair", (x + off[0], y + off[1], 0.7), bh, rgba, solid=False))
    parts.append(Box(f"{name}_base", "chair", (x, y, 0.21), (0.04, 0.04, 0.21), (0.2, 0.2, 0.2, 1), solid=False))
    parts.append(Box(f"{name}_solid", "chair", (x, y, 0.46), (s, s, 0.46), solid=True, small=True, material="proxy"))
    return parts


# ----------------------------------------------------------------------------------------------------
# Warehouse: parallel rack rows along x, main aisles between them, cross aisles at the ends.


def _warehouse(seed: int, rng: np.random.Generator) -> SceneSpec:
    n_rows = int(rng.integers(2, 4))  # 2 or 3 rack rows
    aisle = float(rng.uniform(2.3, 2.8))
    cross = float(rng.uniform(2.4, 2.9))
    depth = 1.0
    width_x = float(rng.uniform(15.0, 18.0))
    depth_y = n_rows * depth + (n_rows + 1) * aisle
    xmin, xmax, ymin, ymax = 0.0, width_x, 0.0, depth_y
    boxes = _outer_walls(xmin, xmax, ymin, ymax, "wall_warehouse")
    landmarks: list[Landmark] = []

    rack_colours = list(rng.permutation(["orange", "blue", "green", "yellow"]))
    split = width_x > 16.0 and bool(rng.random() < 0.7)
    gap_x = float(rng.uniform(width_x * 0.4, width_x * 0.6)) if split else 0.0
    rack_height = 2.4
    for r in range(n_rows):
        yc = aisle * (r + 1) + depth * (r + 0.5)
        colour = rack_colours[r]
        spans = [(cross, gap_x - 1.1), (gap_x + 1.1, width_x - cross)] if split else [(cross, width_x - cross)]
        for s, (x0, x1) in enumerate(spans):
            name = f"shelf{r}_{s}"
            xc, hx = (x0 + x1) / 2, (x1 - x0) / 2
            boxes += _rack(name, xc, yc, hx, depth / 2, rack_height, COLOURS[colour], rng)
            phrase = f"the {colour} shelf" if not split else f"the {'first' if s == 0 else 'second'} {colour} shelf"
            landmarks.append(Landmark(name, "shelf", phrase, (xc, yc)))

    # Pallet stacks in the main aisles, against one side or in the middle.
    aisle_regions: list[tuple[float, float, float, float]] = []
    for a in range(n_rows + 1):
        y0 = a * (aisle + depth)
        aisle_regions.append((cross, width_x - cross, y0, y0 + aisle))
    n_pallets = 0
    for x0, x1, y0, y1 in aisle_regions:
        for _ in range(int(rng.integers(1, 3))):
            if rng.random() < 0.25:
                continue
            px = float(rng.uniform(x0 + 2.0, x1 - 2.0))
            side = rng.choice(["low", "high", "mid"])
            py = {"low": y0 + 0.55, "high": y1 - 0.55, "mid": (y0 + y1) / 2}[str(side)]
            fp = (px - 0.6, px + 0.6, py - 0.5, py + 0.5)
            if _overlaps(fp, [b for b in boxes if b.kind == "pallet"], 1.5):
                continue
            name = f"pallet{n_pallets}"
            boxes += _pallet(name, px, py, float(rng.uniform(0.7, 1.5)), rng)
            landmarks.append(Landmark(name, "pallet", "the pallet", (px, py)))
            n_pallets += 1

    # Packing table at one cross aisle, against the end wall, level with a main aisle.
    t_aisle = aisle_regions[int(rng.integers(len(aisle_regions)))]
    left = bool(rng.random() < 0.5)
    tx = xmin + 0.45 if left else xmax - 0.45
    ty = (t_aisle[2] + t_aisle[3]) / 2
    boxes += _table("table", tx, ty, 0.4, 0.8, "wood")
    landmarks.append(Landmark("table", "table", "the table", (tx, ty)))

    # Exit door on the opposite end wall, level with another aisle.
    d_aisle = aisle_regions[int(rng.integers(len(aisle_regions)))]
    dx = xmax - 0.03 if left else xmin + 0.03
    dy = (d_aisle[2] + d_aisle[3]) / 2
    boxes.append(Box("door_exit", "door", (dx, dy, 1.1), (0.04, 0.6, 1.1), COLOURS["green"], solid=False))
    boxes.append(Box("door_exit_sign", "door", (dx, dy, 2.45), (0.05, 0.3, 0.1), (0.1, 0.9, 0.3, 1), solid=False))
    landmarks.append(Landmark("door_exit", "door", "the green door", (dx, dy)))

    # Box piles in the cross aisles.
    for i in range(int(rng.integers(1, 3))):
        bx = float(rng.uniform(xmin + 0.9, cross - 0.9)) if rng.random() < 0.5 else float(rng.uniform(width_x - cross + 0.9, xmax - 0.9))
        by = float(rng.uniform(ymin + 1.2, ymax - 1.2))
        fp = (bx - 0.35, bx + 0.35, by - 0.35, by + 0.35)
        if _overlaps(fp, [b for b in boxes if b.solid], 0.8):
            continue
        h = float(rng.uniform(0.4, 0.9))
        boxes.append(Box(f"boxpile{i}", "box", (bx, by, h / 2), (0.35, 0.35, h / 2), material="cardboard", small=True))
        landmarks.append(Landmark(f"boxpile{i}", "box", "the stack of boxes", (bx, by)))

    regions = aisle_regions + [(xmin, cross, ymin, ymax), (width_x - cross, xmax, ymin, ymax)]
    m_boxes, m_lms = _place_markers(rng, boxes, regions, 3)
    boxes += m_boxes
    landmarks += m_lms

    # Aisle ends: where each main aisle meets a cross aisle.
    for a, (x0, x1, y0, y1) in enumerate(aisle_regions):
        landmarks.append(Landmark(f"aisle{a}_end_east", "corridor_end", "the end of the aisle", (x1 + 0.8, (y0 + y1) / 2)))
        landmarks.append(Landmark(f"aisle{a}_end_west", "corridor_end", "the end of the aisle", (x0 - 0.8, (y0 + y1) / 2)))

    lights = tuple((float(x), float(ymax / 2), WALL_HEIGHT - 0.3) for x in np.linspace(width_x * 0.2, width_x * 0.8, 3))
    return SceneSpec(
        WAREHOUSE, seed, (xmin, xmax, ymin, ymax), tuple(boxes), tuple(landmarks), lights,
        floor_material="floor_concrete", wall_material="wall_warehouse",
        extras={"aisle": aisle, "cross": cross, "rows": float(n_rows)},
    )


def _rack(name: str, xc: float, yc: float, hx: float, hy: float, height: float, colour: Rgba, rng: np.random.Generator) -> list[Box]:
    """Pallet racking: coloured uprights, grey shelves, a back panel, cardboard boxes; one solid proxy."""
    parts: list[Box] = [Box(f"{name}_solid", "shelf", (xc, yc, height / 2), (hx, hy, height / 2), solid=True, material="proxy")]
    n_up = max(2, int(round(2 * hx / 2.5)) + 1)
    for i, ux in enumerate(np.linspace(xc - hx + 0.05, xc + hx - 0.05, n_up)):
        parts.append(Box(f"{name}_up{i}", "shelf", (float(ux), yc, height / 2), (0.05, hy, height / 2), colour, solid=False))
    for j, z in enumerate((0.1, 0.9, 1.7)):
        parts.append(Box(f"{name}_deck{j}", "shelf", (xc, yc, z), (hx, hy, 0.03), (0.55, 0.55, 0.58, 1), solid=False))
        # A few boxes per level; varied sizes and browns so aisles do not look identical.
        n_box = int(rng.integers(2, 5))
        for k, bx in enumerate(rng.uniform(xc - hx + 0.4, xc + hx - 0.4, n_box)):
            s = float(rng.uniform(0.2, 0.35))
            shade = float(rng.uniform(0.75, 1.0))
            parts.append(Box(f"{name}_b{j}{k}", "box", (float(bx), yc, z + 0.03 + s), (s, min(s, hy - 0.05), s),
                             (0.62 * shade, 0.45 * shade, 0.28 * shade, 1), solid=False))
    parts.append(Box(f"{name}_back", "shelf", (xc, yc, height / 2), (hx, 0.02, height / 2), (0.35, 0.36, 0.4, 1),
                     material="rack_panel", solid=False))
    return parts


def _pallet(name: str, x: float, y: float, stack: float, rng: np.random.Generator) -> list[Box]:
    """Wooden pallet with a wrapped stack of goods on top."""
    shade = float(rng.uniform(0.8, 1.0))
    return [
        Box(f"{name}_base", "pallet", (x, y, 0.075), (0.6, 0.5, 0.075), material="wood", solid=False),
        Box(f"{name}_goods", "pallet", (x, y, 0.15 + stack / 2), (0.55, 0.45, stack / 2),
            (0.6 * shade, 0.45 * shade, 0.3 * shade, 1), material="cardboard", solid=False),
        Box(f"{name}_solid", "pallet", (x, y, (0.15 + stack) / 2), (0.6, 0.5, (0.15 + stack) / 2), solid=True, small=True, material="proxy"),
    ]


# ----------------------------------------------------------------------------------------------------
# Hospital: a long corridor along x with side rooms behind doors, chairs and carts along the walls.


def _hospital(seed: int, rng: np.random.Generator) -> SceneSpec:
    length = float(rng.uniform(16.0, 20.0))
    width = float(rng.uniform(2.5, 3.0))
    room_d = float(rng.uniform(3.0, 3.6))
    xmin, xmax, ymin, ymax = 0.0, length, -room_d, width + room_d
    boxes = _outer_walls(xmin, xmax, ymin, ymax, "wall_hospital")
    landmarks: list[Landmark] = []
    t, h = WALL_THICKNESS / 2, WALL_HEIGHT / 2
    door_w = 1.2
    door_colours = list(rng.permutation(["blue", "red", "yellow", "green", "purple", "orange"]))
    n_door = 0
    rooms: list[tuple[float, float, float, float]] = []
    doors: list[tuple[float, float]] = []  # (x, wall side y) of each door gap

    for side, (wall_y, ry0, ry1) in enumerate(((0.0, ymin, 0.0), (width, width, ymax))):
        # Partition this side into rooms; each room gets one door gap in the corridor wall.
        edges = [0.0]
        while edges[-1] < length - 3.0:
            edges.append(min(length, edges[-1] + float(rng.uniform(3.4, 4.4))))
        edges[-1] = length
        segments: list[tuple[float, float]] = []
        cursor = 0.0
        for i in range(len(edges) - 1):
            x0, x1 = edges[i], edges[i + 1]
            if x1 - x0 < 2.5:
                continue
            dx = float(rng.uniform(x0 + 0.3 + door_w / 2, x1 - 0.3 - door_w / 2))
            segments.append((cursor, dx - door_w / 2))
            cursor = dx + door_w / 2
            colour = door_colours[n_door % len(door_colours)]
            name = f"door{n_door}"
            sgn = -1.0 if side == 0 else 1.0
            # Door frame (coloured) and the open leaf standing into the room.
            boxes.append(Box(f"{name}_lintel", "door", (dx, wall_y, 2.45), (door_w / 2 + 0.08, t + 0.02, 0.4 + 0.35), COLOURS[colour], solid=False))
            for k, fx in enumerate((dx - door_w / 2 - 0.04, dx + door_w / 2 + 0.04)):
                boxes.append(Box(f"{name}_jamb{k}", "door", (fx, wall_y, 1.05), (0.05, t + 0.03, 1.05), COLOURS[colour], solid=False))
            leaf_x = dx + door_w / 2 - 0.03
            boxes.append(Box(f"{name}_leaf", "door", (leaf_x, wall_y + sgn * (door_w / 2 + t), 1.0), (0.025, door_w / 2 - 0.05, 1.0),
                             tuple(0.6 * c for c in COLOURS[colour][:3]) + (1.0,), solid=True, small=False))
            landmarks.append(Landmark(name, "door", f"the {colour} door", (dx, wall_y)))
            doors.append((dx, wall_y))
            n_door += 1
            # Room partitions (walls along y) and furniture.
            if i + 1 < len(edges) - 1:
                boxes.append(Box(f"part{side}_{i}", "wall", (x1, (ry0 + ry1) / 2, h), (t, (ry1 - ry0) / 2, h), material="wall_hospital"))
            rooms.append((x0 + 0.2, x1 - 0.2, ry0 + 0.1, ry1 - 0.1) if side == 1 else (x0 + 0.2, x1 - 0.2, ry0 + 0.1, ry1 - 0.1))
            boxes += _room_furniture(f"room{side}_{i}", (x0, x1, ry0, ry1), side, dx, rng)
        segments.append((cursor, length))
        for k, (sx0, sx1) in enumerate(segments):
            if sx1 - sx0 > 0.01:
                boxes.append(Box(f"cwall{side}_{k}", "wall", ((sx0 + sx1) / 2, wall_y, h), ((sx1 - sx0) / 2, t, h), material="wall_hospital"))
    landmarks += [lm for lm in _room_landmarks(boxes)]

    # Corridor end: a bright window in the far wall, an exit door at the near end.
    boxes.append(Box("window_end", "window", (xmax - 0.02, width / 2, 1.6), (0.03, width / 2 - 0.3, 0.7), (0.7, 0.88, 1.0, 1), solid=False))
    landmarks.append(Landmark("corridor_end", "corridor_end", "the end of the corridor", (xmax - 0.3, width / 2)))
    boxes.append(Box("door_exit", "door", (xmin + 0.03, width / 2, 1.1), (0.04, 0.8, 1.1), COLOURS["red"], solid=False))
    landmarks.append(Landmark("door_exit", "door", "the exit door", (xmin + 0.3, width / 2)))

    # Chairs along the corridor walls, away from door gaps.
    n_chair = 0
    for _ in range(int(rng.integers(2, 5))):
        side = int(rng.integers(2))
        cx = float(rng.uniform(1.5, length - 1.5))
        if any(abs(cx - d[0]) < door_w for d in doors):
            continue
        cy = 0.0 + t + 0.3 if side == 0 else width - t - 0.3
        fp = (cx - 0.25, cx + 0.25, cy - 0.25, cy + 0.25)
        if _overlaps(fp, [b for b in boxes if b.kind == "chair" and b.solid], 0.3):
            continue
        colour = (0.2, 0.45, 0.65, 1.0) if side == 0 else (0.6, 0.25, 0.25, 1.0)
        name = f"chair{n_chair}"
        boxes += _chair(name, cx, cy, "+y" if side == 0 else "-y", colour)
        landmarks.append(Landmark(name, "chair", "the chair", (cx, cy)))
        n_chair += 1

    # A cart (and sometimes a wheelchair-sized box) standing in the corridor.
    for i in range(int(rng.integers(1, 3))):
        cx = float(rng.uniform(2.5, length - 2.5))
        cy = float(rng.choice([t + 0.45, width / 2, width - t - 0.45]))
        fp = (cx - 0.5, cx + 0.5, cy - 0.3, cy + 0.3)
        if _overlaps(fp, [b for b in boxes if b.solid and b.kind != "wall"], 1.0) or any(abs(cx - d[0]) < 1.2 for d in doors):
            continue
        boxes.append(Box(f"cart{i}", "cart", (cx, cy, 0.5), (0.5, 0.3, 0.5), (0.85, 0.85, 0.9, 1), material="metal", small=True))
        landmarks.append(Landmark(f"cart{i}", "cart", "the cart", (cx, cy)))

    corridor = (xmin, xmax, 0.0, width)
    m_boxes, m_lms = _place_markers(rng, boxes, [corridor, corridor] + rooms, 3)
    boxes += m_boxes
    landmarks += m_lms
    lights = tuple((float(x), width / 2, WALL_HEIGHT - 0.2) for x in np.linspace(length * 0.15, length * 0.85, 4))
    return SceneSpec(
        HOSPITAL, seed, (xmin, xmax, ymin, ymax), tuple(boxes), tuple(landmarks), lights,
        floor_material="floor_tile", wall_material="wall_hospital",
        extras={"corridor_width": width, "room_depth": room_d},
    )


def _room_furniture(name: str, room: tuple[float, float, float, float], side: int, door_x: float, rng: np.random.Generator) -> list[Box]:
    """A bed against the back wall and, in some rooms, a table or a chair."""
    x0, x1, y0, y1 = room
    t = WALL_THICKNESS / 2
    back_y = y0 + t if side == 0 else y1 - t
    sgn = 1.0 if side == 0 else -1.0
    # Bed at the side of the room away from the door.
    bx = x0 + 0.8 if door_x > (x0 + x1) / 2 else x1 - 0.8
    by = back_y + sgn * 1.05
    parts = [
        Box(f"{name}_bed", "bed", (bx, by, 0.3), (0.48, 1.0, 0.3), (0.92, 0.92, 0.95, 1), solid=True, small=True),
        Box(f"{name}_pillow", "bed", (bx, back_y + sgn * 0.25, 0.65), (0.35, 0.15, 0.06), (1, 1, 1, 1), solid=False),
    ]
    roll = rng.random()
    ox = x1 - 0.7 if bx < (x0 + x1) / 2 else x0 + 0.7
    oy = back_y + sgn * 0.6
    if roll < 0.4:
        parts += _table(f"{name}_table", ox, oy, 0.4, 0.3, "wood")
    elif roll < 0.8:
        parts += _chair(f"{name}_chair", ox, oy, "+y" if side == 0 else "-y", (0.3, 0.55, 0.4, 1))
    return parts


def _room_landmarks(boxes: list[Box]) -> list[Landmark]:
    """Name the furniture inside rooms (one 'table' landmark per room table, beds, chairs)."""
    out: list[Landmark] = []
    for b in boxes:
        if not b.solid or not b.name.startswith("room"):
            continue
        if b.kind == "table":
            out.append(Landmark(b.name.removesuffix("_solid"), "table", "the table", b.center[:2]))
        elif b.kind == "bed":
            out.append(Landmark(b.name, "bed", "the bed", b.center[:2]))
        elif b.kind == "chair":
            out.append(Landmark(b.name.removesuffix("_solid"), "chair", "the chair", b.center[:2]))
    return out
