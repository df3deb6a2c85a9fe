"""The paper's navigation strategy, found in recorded paths.

Eggen & Strümke describe what their trained L = 45 agent does: it "proceeds
in a direct trajectory toward the center of the environment, and
subsequently rotates until detecting the visual cue to adjust the navigation
path towards the platform" (their Fig. 1). This module labels a recorded
episode (trajectories.csv or an eval's trace.csv: one row per step with x, y,
heading, action) with that strategy, `centre-scan-cue`, and with the parts
that make it up, so that a report can count it. docs/measures.md defines it
(section "Centre, scan, cue"); the defaults below are the ones defined there.

An episode is `centre-scan-cue` when all four hold:
  centre  the first scan bout (below) starts within `centre_fraction` x R of
          the arena centre (R the pool radius, or half the square's side),
          and the path up to it is a run toward the centre: its length is at
          most `run_slack` x the fall in distance from the centre;
  scan    a scan bout: at least `min_turns` consecutive turn actions (left or
          right, no forward move or stay between them);
  cue     the landmark (circular_mwm) or poster (square_mwm) is in view at
          the bout's end, and was not in view at its start;
  goal    after the bout the agent reaches the platform, along a path at most
          `goal_slack` x the straight distance from the bout's end to the
          platform's edge (plus one step).
"""

import math
from dataclasses import dataclass

STAY, RIGHT, LEFT, FORWARD = 0, 1, 2, 3


@dataclass(frozen=True)
class Arena:
    """What the label needs of an arena, from a trial's resolved.toml [env]."""

    shape: str  # "circle" or "square"
    radius: float  # circle: pool radius; square: half the side
    num_sight_lines: int
    field_of_view: float
    # circle: the landmark arc [start, start + 2 pi fraction)
    landmark_start: float = 0.0
    landmark_fraction: float = 0.125
    # square: the poster's wall and extent along it (fractions of the wall)
    poster_wall: str = "north"
    poster_center: float = 0.5
    poster_width: float = 1.0 / 6.0
    step_size: float = 1.0

    @staticmethod
    def from_env(env, plugin):
        """Arena of an [env] table (a dict) of plugin circular_mwm or square_mwm;
        None for other plugins."""
        common = dict(
            num_sight_lines=int(env.get("num_sight_lines", 12)),
            field_of_view=float(env.get("field_of_view", 1.0)),
            step_size=float(env.get("step_size", 1.0)),
        )
        if plugin == "circular_mwm":
            return Arena(
                "circle",
                float(env.get("radius", 10.0)),
                landmark_start=float(env.get("landmark_start", 0.0)),
                landmark_fraction=float(env.get("landmark_fraction", 0.125)),
                **common,
            )
        if plugin == "square_mwm":
            return Arena(
                "square",
                float(env.get("side", 20.0)) / 2.0,
                poster_wall=str(env.get("poster_wall", "north")),
                poster_center=float(env.get("poster_center", 0.5)),
                poster_width=float(env.get("poster_width", 1.0 / 6.0)),
                **common,
            )
        return None


def _ray_angles(arena, heading):
    n = arena.num_sight_lines
    if n == 1:
        return [heading]
    return [heading + (i / (n - 1) - 0.5) * arena.field_of_view for i in range(n)]


def _cue_hit_circle(arena, x, y, angle):
    dx, dy = math.cos(angle), math.sin(angle)
    b = x * dx + y * dy
    c = x * x + y * y - arena.radius * arena.radius
    t = -b + math.sqrt(max(b * b - c, 0.0))
    hx, hy = x + t * dx, y + t * dy
    polar = math.atan2(hy, hx) % (2.0 * math.pi)
    offset = (polar - arena.landmark_start) % (2.0 * math.pi)
    return offset < 2.0 * math.pi * arena.landmark_fraction


def _cue_hit_square(arena, x, y, angle):
    h = arena.radius
    dx, dy = math.cos(angle), math.sin(angle)
    best = (math.inf, None)
    for wall, t in (
        ("east", (h - x) / dx if dx > 0 else math.inf),
        ("west", (-h - x) / dx if dx < 0 else math.inf),
        ("north", (h - y) / dy if dy > 0 else math.inf),
        ("south", (-h - y) / dy if dy < 0 else math.inf),
    ):
        if t < best[0]:
            best = (t, wall)
    t, wall = best
    if wall != arena.poster_wall:
        return False
    hx, hy = x + t * dx, y + t * dy
    # Fraction along the wall from its left end as seen from the centre.
    frac = {
        "north": (hx + h) / (2 * h),
        "east": (h - hy) / (2 * h),
        "south": (h - hx) / (2 * h),
        "west": (hy + h) / (2 * h),
    }[wall]
    lo = arena.poster_center - arena.poster_width / 2
    return lo <= frac < lo + arena.poster_width


def cue_in_view(arena, x, y, heading):
    """Whether any sight line from (x, y) at `heading` ends on the cue."""
    hit = _cue_hit_circle if arena.shape == "circle" else _cue_hit_square
    return any(hit(arena, x, y, a) for a in _ray_angles(arena, heading))


def _centre_distance(arena, x, y):
    return math.hypot(x, y)


@dataclass
class Label:
    """The strategy label of one episode and its parts."""

    centre: bool
    scan: bool
    cue: bool
    goal: bool
    scan_start: int  # row index of the first scan bout's start; -1 without one
    scan_turns: int

    @property
    def centre_scan_cue(self):
        return self.centre and self.scan and self.cue and self.goal


def label_episode(
    arena,
    rows,
    platform,
    success,
    centre_fraction=0.5,
    min_turns=2,
    run_slack=1.3,
    goal_slack=1.5,
):
    """Label one episode.

    rows: its steps in order, each a (x, y, heading, action) tuple; row 0 is
    the start pose (action -1), row k the pose after the k-th action.
    platform: (x, y, radius). success: whether the episode reached it.
    """
    if len(rows) < 2:
        return Label(False, False, False, False, -1, 0)
    actions = [r[3] for r in rows]
    # The first bout of >= min_turns consecutive turns. The bout of rows
    # k..m-1 (actions of rows k+1..m) starts at the pose of row k.
    start, k = -1, 1
    while k < len(rows):
        if actions[k] in (LEFT, RIGHT):
            m = k
            while m < len(rows) and actions[m] in (LEFT, RIGHT):
                m += 1
            if m - k >= min_turns:
                start, turns = k - 1, m - k
                break
            k = m
        else:
            k += 1
    if start < 0:
        return Label(False, False, False, False, -1, 0)
    end = start + turns
    x0, y0 = rows[0][0], rows[0][1]
    xs, ys = rows[start][0], rows[start][1]
    path = sum(
        math.hypot(rows[i + 1][0] - rows[i][0], rows[i + 1][1] - rows[i][1]) for i in range(start)
    )
    fall = _centre_distance(arena, x0, y0) - _centre_distance(arena, xs, ys)
    centre = (
        _centre_distance(arena, xs, ys) <= centre_fraction * arena.radius
        and fall > 0
        and path <= run_slack * fall + 1e-9
    )
    cue = cue_in_view(arena, *rows[end][:3]) and not cue_in_view(arena, *rows[start][:3])
    goal = False
    if success:
        px, py, pr = platform
        straight = max(math.hypot(rows[end][0] - px, rows[end][1] - py) - pr, 0.0)
        after = sum(
            math.hypot(rows[i + 1][0] - rows[i][0], rows[i + 1][1] - rows[i][1])
            for i in range(end, len(rows) - 1)
        )
        goal = after <= goal_slack * straight + arena.step_size + 1e-9
    return Label(centre, True, cue, goal, start, turns)


PARTS = ("centre", "scan", "cue", "goal")


def read_paths(path):
    """A trajectories.csv or trace.csv as {episode: [(x, y, heading, action), ...]},
    or None when it lacks a column the label needs (heading, action)."""
    import pandas as pd

    need = ["episode", "step", "x", "y", "heading", "action"]
    try:
        df = pd.read_csv(path, usecols=lambda c: c in need)
    except (OSError, ValueError):
        return None
    if any(c not in df.columns for c in need):
        return None
    out = {}
    for e, g in df.groupby("episode", sort=True):
        g = g.sort_values("step", kind="stable")
        out[int(e)] = list(zip(g["x"].tolist(), g["y"].tolist(), g["heading"].tolist(),
                               g["action"].astype(int).tolist()))
    return out


def label_paths(arena, paths, episodes):
    """{episode: Label} for the recorded paths whose episode has a row in
    `episodes` (a DataFrame of episodes.csv: success, platform_x/y/radius)."""
    rows = {int(e): r for e, r in zip(episodes["episode"], episodes.to_dict("records"))}
    out = {}
    for e, path in paths.items():
        r = rows.get(e)
        if r is None:
            continue
        try:
            platform = (float(r["platform_x"]), float(r["platform_y"]),
                        float(r["platform_radius"]))
        except (KeyError, TypeError, ValueError):
            continue
        present = int(r.get("platform_present", 1) or 0) == 1
        success = present and float(r.get("success", 0) or 0) > 0
        out[e] = label_episode(arena, path, platform, success)
    return out


def shares(labels):
    """Share of episodes with each part and with the whole strategy ("all")."""
    n = len(labels)
    if not n:
        return {}
    out = {p: sum(1 for l in labels if getattr(l, p)) / n for p in PARTS}
    out["all"] = sum(1 for l in labels if l.centre_scan_cue) / n
    return out
