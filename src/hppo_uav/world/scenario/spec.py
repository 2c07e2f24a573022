"""The scenario types: a fixed map (``FixedMap``) or a generator's settings (``GeneratorSpec``),
the limits a scenario file must keep, the structured families' constants, mixtures of generators
and the presets."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hppo_uav.errors import UserError
from hppo_uav.world.config import DisturbanceConfig


@dataclass(frozen=True)
class Arena:
    length_m: float = 1000.0
    """Extent along x (paper: 1000 m)."""
    width_m: float = 600.0
    """Extent along y (paper: 600 m)."""


@dataclass(frozen=True)
class Threat:
    """A circular threat zone; a moving one has a non-zero velocity and reflects at the border."""

    x_m: float
    y_m: float
    radius_m: float
    vx_mps: float = 0.0
    vy_mps: float = 0.0


Ring = tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class PolygonThreat:
    """A static polygonal no-fly zone (a building, a restricted area): a shell and its holes, each
    an open ring of (x, y) vertices in metres (the last vertex joins the first). As read from a file
    (``validate_polygon``) the shell runs counter-clockwise and the holes clockwise."""

    shell: Ring
    holes: tuple[Ring, ...] = ()

    @property
    def n_edges(self) -> int:
        return len(self.shell) + sum(len(h) for h in self.holes)


@dataclass(frozen=True)
class FixedMap:
    """One fixed layout, replayed at every reset."""

    start_xy_m: tuple[float, float]
    target_xy_m: tuple[float, float]
    heading_deg: float = 0.0
    speed_mps: float | None = None
    """None: the world config's initial speed."""
    static_threats: tuple[Threat, ...] = ()
    moving_threats: tuple[Threat, ...] = ()
    arena: Arena = field(default_factory=Arena)
    name: str = "map"
    disturbances: DisturbanceConfig | None = None
    """The file's ``disturbances:`` section: used unless the world config sets disturbances."""
    polygon_threats: tuple[PolygonThreat, ...] = ()
    """Static polygonal threats (``polygon_threats:``), beside the circles."""

    @property
    def n_threats(self) -> int:
        """Circle threats (the polygons have their own slots: ``n_polygons``)."""
        return len(self.static_threats) + len(self.moving_threats)

    @property
    def n_polygons(self) -> int:
        return len(self.polygon_threats)

    @property
    def n_polygon_edges(self) -> int:
        return sum(p.n_edges for p in self.polygon_threats)


@dataclass(frozen=True)
class GeneratorSpec:
    """Random layouts as in paper section 5.1 (start and target boxes, threat counts and radii)."""

    n_static: int = 4
    n_moving: int = 1
    radius_range_m: tuple[float, float] = (10.0, 200.0)
    threat_speed_mps: float = 2.0
    start_box_m: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 60.0), (0.0, 300.0))
    """((x_lo, x_hi), (y_lo, y_hi)) of the start (paper: x0 in [0, 60], y0 in [0, 300])."""
    target_box_m: tuple[tuple[float, float], tuple[float, float]] = ((900.0, 1000.0), (500.0, 600.0))
    """((x_lo, x_hi), (y_lo, y_hi)) of the target (paper: xt in [900, 1000], yt in [500, 600])."""
    start_clearance_m: float = 50.0
    """Every threat edge keeps at least this from the start (else the threat is redrawn)."""
    target_clearance_m: float = 50.0
    """Every threat edge keeps at least this from the target (else the threat is redrawn)."""
    heading_jitter_deg: float = 0.0
    """The start heading points at the target, plus a uniform error of up to this."""
    path_margin_m: float = 10.0
    """The path check keeps this clearance from every threat (the world's d_safe by default)."""
    grid_cell_m: float = 10.0
    """Cell size of the path check."""
    max_threat_redraws: int = 200
    max_draws: int = 10_000
    verified: bool = False
    """Keep only layouts the full-knowledge planner solves (a plan flown by the world's physics, so
    provably solvable, moving threats included); the others are drawn again. Resets cost a plan
    each (milliseconds, up to the planner's time limit)."""
    arena: Arena = field(default_factory=Arena)
    name: str = "generator"
    disturbances: DisturbanceConfig | None = None
    """The file's ``disturbances:`` section: used unless the world config sets disturbances."""
    n_polygons: int = 0
    """Building-like polygons (polygon clutter, ``world/clutter.py``) instead of circles: a generator
    draws either circles or polygons, so with n_polygons > 0 n_static and n_moving must be 0."""
    polygon_size_m: tuple[float, float] = (30.0, 90.0)
    """Range of a clutter polygon's longer side."""
    # Structured layout families (docs/curriculum.md). With the default family "random" none of the
    # fields below is read and the generator draws the paper's layouts.
    family: str = "random"
    """"random" (the paper's: n_static + n_moving circles anywhere), "walls" (walls of touching
    circles across the route, each with one or more gaps), "corridor" (a wall whose only opening
    leads into a channel between two rows of circles) or "crossing" (n_moving threats whose paths
    cross the start-target line about when a UAV flying straight gets there). Every family adds
    n_static random static circles (and walls and corridor n_moving random moving ones, as the paper)."""
    wall_count: tuple[int, int] = (1, 2)
    """walls: how many walls (uniform integer in the range); each gets its own share of wall_x_m."""
    wall_x_m: tuple[float, float] = (300.0, 700.0)
    """walls and corridor: where a wall crosses the arena's middle line (its centre's x)."""
    wall_radius_m: tuple[float, float] = (20.0, 35.0)
    """walls and corridor: radius of a wall's circles (one radius per wall), centres 1.8 radii apart."""
    wall_tilt_deg: float = 20.0
    """walls: a wall leans by up to this from the y axis."""
    gap_count: tuple[int, int] = (1, 2)
    """walls: gaps per wall."""
    gap_width_m: tuple[float, float] = (60.0, 110.0)
    """walls: free width of a gap between the edges of its two circles (the corridor's opening is its width)."""
    far_gap_share: float = 0.3
    """walls: share of walls whose first gap lies at the end of the wall far from the straight route
    (against the border)."""
    corridor_width_m: tuple[float, float] = (70.0, 120.0)
    """corridor: free width between the two rows."""
    corridor_length_m: tuple[float, float] = (200.0, 350.0)
    """corridor: length of the channel behind the wall."""
    mix: tuple[GeneratorSpec, ...] = ()
    """A mixture: each layout comes from one of these generators, picked with ``mix_weights`` (one
    uniform number of the env's stream, then the member's draw). The mixture's own threat fields
    then only size the slots (``mixture``)."""
    mix_weights: tuple[float, ...] = ()

    @property
    def n_threats(self) -> int:
        """Circle threats (the polygons have their own slots: ``n_polygons``); for a structured family
        the most circles one of its layouts holds, for a mixture the most of any member."""
        if self.mix:
            return max(m.n_threats for m in self.mix)
        return self.n_static + self.n_moving + structure_slots(self)

    @property
    def n_polygon_edges(self) -> int:
        return self.n_polygons * CLUTTER_MAX_EDGES

    def leaves(self) -> list[tuple[GeneratorSpec, float]]:
        """The plain generators this one draws from and their shares (itself with share 1 when it is
        no mixture; nested mixtures flattened)."""
        if not self.mix:
            return [(self, 1.0)]
        total = sum(self.mix_weights)
        return [(leaf, w / total * share) for m, w in zip(self.mix, self.mix_weights, strict=True)
                for leaf, share in m.leaves()]


Scenario = FixedMap | GeneratorSpec


MAX_THREATS = 500
"""Most threats of each kind a scenario file may ask for."""


MAX_POLYGON_VERTICES = 5_000
"""Most vertices of all the polygons of a scenario file together."""


MAX_GRID = 10_000
"""Most path-check cells along the longer side of the arena."""


MAX_SCENARIO_BYTES = 256 * 1024
"""Largest scenario file read. A map of 2 x MAX_THREATS threats written by ``scenario sample`` takes
about 140 kB; the limit keeps parsing any file under a few seconds and its memory small."""


MAX_NESTING = 64
"""Deepest nesting of [ and { a scenario file may have (a scenario needs 3; deep nesting makes the
YAML parser slow and ends in a RecursionError)."""


MAX_ARENA_M = 100_000.0
"""Longest arena side (100 km): the path check's default 10 m grid then has at most MAX_GRID cells a side."""


MAX_SPEED_MPS = 1000.0
"""Fastest threat velocity component, threat speed or start speed a file may give (numbers far
beyond the physics' scale would overflow the motion and the pictures)."""


FAMILIES = ("random", "walls", "corridor", "crossing")
"""The layout families of ``GeneratorSpec.family``, in the order of their codes in the packed generator."""


WALL_SPACING = 1.8
"""Centres of a wall's neighbouring circles lie this many radii apart (the circles overlap a little)."""


MAX_GAPS = 8
"""Most gaps a wall may have."""
CLUTTER_MAX_EDGES = 8
"""Edges of the largest clutter building (a U, or a block round a courtyard)."""


def _row_circles(length_m: float, radius_m: float) -> int:
    """Circles of a row of this length: both ends and at most WALL_SPACING radii apart (the kernels count alike)."""
    return int(math.ceil(length_m / (WALL_SPACING * radius_m))) + 1


def structure_slots(spec: GeneratorSpec) -> int:
    """The most circles a structured family's walls or rows take in one layout (0 for "random" and
    "crossing"), beside the n_static + n_moving random ones."""
    if spec.family == "walls":
        length = spec.arena.width_m / math.cos(math.radians(spec.wall_tilt_deg))
        return spec.wall_count[1] * _row_circles(length, spec.wall_radius_m[0])
    if spec.family == "corridor":
        return (_row_circles(spec.arena.width_m, spec.wall_radius_m[0])
                + 2 * _row_circles(spec.corridor_length_m[1], spec.wall_radius_m[0]))
    return 0


def mixture(name: str, members: list[GeneratorSpec] | tuple[GeneratorSpec, ...],
            weights: list[float] | tuple[float, ...] | None = None, verified: bool = False) -> GeneratorSpec:
    """A generator that draws each layout from one of ``members`` (equal shares by default). Its
    threat fields size the world: n_moving and threat_speed_mps are the members' largest (the
    observation's bounds), n_threats the most slots of any member. Members draw circles only and
    share one arena."""
    members = tuple(members)
    weights = tuple(float(w) for w in (weights if weights is not None else [1.0] * len(members)))
    if not members:
        raise UserError(f"scenario {name}: a mixture needs at least one member")
    if len(weights) != len(members):
        raise UserError(f"scenario {name}: {len(members)} members but {len(weights)} weights")
    if any(not (math.isfinite(w) and w >= 0) for w in weights) or sum(weights) <= 0:
        raise UserError(f"scenario {name}: mixture weights must be >= 0 and not all 0, got {list(weights)}")
    for m in members:
        if not isinstance(m, GeneratorSpec):
            raise UserError(f"scenario {name}: a mixture's members are generators, got a fixed map ({m.name})")
        if any(leaf.n_polygons for leaf, _ in m.leaves()):
            raise UserError(f"scenario {name}: member {m.name} draws polygons; a mixture draws circles only")
        if m.arena != members[0].arena:
            raise UserError(f"scenario {name}: member {m.name} has another arena than {members[0].name}")
    leaves = [leaf for m in members for leaf, _ in m.leaves()]
    moving = [leaf for leaf in leaves if leaf.n_moving]
    return GeneratorSpec(n_static=0, n_moving=max((leaf.n_moving for leaf in leaves), default=0),
                         threat_speed_mps=max((leaf.threat_speed_mps for leaf in moving), default=0.0),
                         arena=members[0].arena, name=name, mix=members, mix_weights=weights, verified=verified)


_WALLS = GeneratorSpec(family="walls", n_static=0, n_moving=1, radius_range_m=(10.0, 60.0), name="walls")


_CORRIDOR = GeneratorSpec(family="corridor", n_static=0, n_moving=0, name="corridor")


_CLUTTER_SMALL = GeneratorSpec(n_static=40, n_moving=0, radius_range_m=(10.0, 30.0), name="clutter-small")


_CROSSING = GeneratorSpec(family="crossing", n_static=3, n_moving=5, radius_range_m=(20.0, 60.0),
                          threat_speed_mps=3.0, name="crossing-traffic")


PRESETS: dict[str, GeneratorSpec] = {
    "paper-5": GeneratorSpec(n_static=4, n_moving=1, name="paper-5"),
    "paper-10": GeneratorSpec(n_static=7, n_moving=3, name="paper-10"),
    "paper-15": GeneratorSpec(n_static=8, n_moving=7, name="paper-15"),
    # polygon clutter (docs/polygons.md): random buildings in the paper's arena, boxes and clearances
    "clutter-12": GeneratorSpec(n_static=0, n_moving=0, n_polygons=12, name="clutter-12"),
    "clutter-24": GeneratorSpec(n_static=0, n_moving=0, n_polygons=24, polygon_size_m=(25.0, 70.0),
                                name="clutter-24"),
    # structured families (docs/curriculum.md) and their mixture with the paper's presets
    "walls": _WALLS,
    "corridor": _CORRIDOR,
    "clutter-small": _CLUTTER_SMALL,
    "crossing-traffic": _CROSSING,
}


PRESETS["mixed"] = mixture("mixed", [PRESETS[name] for name in (
    "paper-5", "paper-10", "paper-15", "walls", "corridor", "clutter-small", "crossing-traffic")])
