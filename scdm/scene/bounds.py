"""Input bounds: how big and how extreme an accepted input may be, and reading within them.

The app drives a robot and serves every browser from one process, so no input
may take unbounded time or memory, and none may crash the loader. Each bound
is a documented constant (README, "Security and safety"); going past it gives
an :class:`~scdm.InputError` or :class:`~scdm.SceneError` that names the field
and the bound. Values are quoted in messages only as a short :func:`excerpt`.

This module also reads scene files (:func:`read_text_file`): a regular file
only, at most :data:`MAX_SCENE_BYTES`, strict UTF-8, so that ``/dev/zero``, a
FIFO or a huge file is refused at once, and checks a decoded JSON tree
(:func:`tree_problems`) for lone surrogates and nesting before anything else
walks it.
"""

from __future__ import annotations

import math
import os
import pathlib
import re
import stat

import numpy as np

from scdm.errors import FieldPath, InputError, Problem

MAX_SCENE_BYTES = 5_000_000
"""Largest scene file or upload (bytes)."""
MAX_NESTING = 32
"""Deepest nesting of JSON arrays and objects in a scene (a scene needs 5)."""
MAX_CONTROL_POINTS = 1_000
"""Most path control points in a scene."""
MAX_OBSTACLES = 1_000
"""Most obstacles in a scene."""
MAX_MESH_TRIANGLES = 100_000
"""Most mesh triangles in a scene, over all its mesh obstacles."""
MAX_N_LINKS = 200
"""Most links of a robot."""
MAX_COORDINATE = 1e6
"""Largest magnitude of a coordinate or a length in a scene (mm; 1 km)."""
LIMIT_RANGES: dict[str, tuple[float, float]] = {
    "v_max": (1e-6, 1e5),
    "a_max": (1e-6, 1e7),
    "period": (1e-4, 10.0),
}
"""Accepted ranges (inclusive) of the motion limits: mm/s, mm/s^2 and s."""
MAX_HEAD_LENGTHS = 100_000
"""Most head sliding lengths one ``--head`` specification may ask for."""
MAX_PLAN_SAMPLES = 100_000
"""Most control samples a planned motion may have (33 minutes at 20 ms)."""
MAX_JOINT_SAMPLES = 4_000_000
"""Most joint points (samples x (n_links + 1)) one solve or plan may compute."""
MAX_PLAN_JOINT_POINTS = 1_000_000
"""Most joint points (samples x (n_links + 1)) ``plan`` may time-scale: about 30 s and 1 GB.

The cost model of a plan (``python -m benchmarks.bench_cost``): time and memory grow
with the joint points, about 30 us and 1.5 kB each on a 2-core machine (200 links
over 19,811 samples took 103 s and 6 GB)."""
MAX_PLAN_WORK = 50_000_000
"""Most samples x (n_links + 1)^2 ``plan`` may take on: a long robot costs more per joint
point (its actuators' check, cables per link); 200 links over 4,900 samples took 105 s and
2.7 GB, 50 links over 19,195 samples (49.9 million) 30 s and 1 GB."""
MAX_PLAN_GRID_POINTS = 4_000_000
"""Most joint points (grid nodes x (n_links + 1)) of a plan's path model: the time scaling
samples the whole motion on a grid of head lengths (at most L / 16 apart, refined around every
breakpoint) and keeps every joint point, cable length and their slopes and curvatures there,
about 250 bytes per joint point (4 million: about 1 GB and 20 s on a 2-core machine)."""
MAX_PLAN_STAGGER_WORK = 30_000_000
"""Most poses x (n_links + 1)^2 of a plan whose cable holes are staggered
(``robot.cables.stagger_deg`` not 0): each cable then crosses every joint before it at an
angle of its own, N^2 crossings per pose (200 links on 2,640 grid nodes, 107 million, took
35 s). Bounds the path model's grid nodes, and the samples (which are checked about a dozen
times) to a twelfth of it."""
MAX_CHECK_LINKS = 1_000_000
"""Most link positions (head lengths x n_links) ``check`` may check: about 15 us each."""
MAX_CHECK_PAIRS = 100_000_000
"""Most (link position, obstacle) pairs ``check`` may measure (head lengths x n_links x
obstacles): about 0.1 us each."""
MAX_SWEEP = 100_000
"""Most n_links x control points for the holding region (its pieces grow as both; 200
links on 1000 points made 800,000 pieces and took 23 s before any obstacle was looked at)."""
MAX_REGION_MESH_PAIRS = 10_000_000
"""Most (region core, mesh triangle) pairs ``check`` may measure: the region's cores
against every triangle, about 1.5 us each."""
EXCERPT_CHARS = 80
"""Longest quotation of a bad value in a message."""


def excerpt(value: object, limit: int = EXCERPT_CHARS) -> str:
    """A short quotation of ``value`` for a message, never longer than ``limit`` characters.

    Lists and objects are described by their size, not printed: a list of a
    million zeros is "a list of 1000000 items". Strings are quoted with
    escapes (a lone surrogate shows as ``\\udcff``), so the result is always
    encodable.
    """
    if isinstance(value, list | tuple | dict) and not _small(value):
        kind = "an object with" if isinstance(value, dict) else "a list of"
        text = f"{kind} {len(value)} items"
    elif isinstance(value, str):
        text = ascii(value[: limit + 1])
    else:
        try:
            text = ascii(value)
        except ValueError:  # an integer beyond Python's digit limit for str()
            text = "an integer of thousands of digits"
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return text


def _small(value: list | tuple | dict) -> bool:
    """A container short and flat enough to quote whole."""
    items = value.values() if isinstance(value, dict) else value
    return len(value) <= 8 and all(
        isinstance(v, int | float | bool | type(None)) or (isinstance(v, str) and len(v) < 20)
        for v in items
    )


def finite_float(value: object) -> float | None:
    """``value`` as a float when it is a real, finite, non-boolean number, else None.

    Huge integers (a 401-digit one) are not finite here rather than an OverflowError.
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        return None
    try:
        out = float(value)
    except OverflowError:
        return None
    return out if math.isfinite(out) else None


def read_text_file(path: str | pathlib.Path, *, what: str = "scene file") -> str:
    """The text of a regular file of at most :data:`MAX_SCENE_BYTES` bytes, strict UTF-8.

    The file is opened without blocking (a FIFO with no writer does not
    hang) and checked to be a regular file before anything is read; at most
    one byte more than the bound is read.

    Raises:
        InputError: not a regular file, unreadable, too large, or not UTF-8.
    """
    where = excerpt(str(path))
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise InputError(Problem(where, f"cannot be read: {exc.strerror}")) from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise InputError(Problem(where, f"is not a regular file; a {what} must be one"))
        if info.st_size > MAX_SCENE_BYTES:
            raise InputError(Problem(where, _too_large(info.st_size, what)))
        chunks: list[bytes] = []
        size = 0
        while size <= MAX_SCENE_BYTES:
            chunk = os.read(fd, MAX_SCENE_BYTES + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise InputError(Problem(where, f"cannot be read: {exc.strerror}")) from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > MAX_SCENE_BYTES:
        raise InputError(Problem(where, _too_large(len(data), what)))
    return decode_text(data, where=where)


def decode_text(data: bytes, *, where: str = "") -> str:
    """``data`` as strict UTF-8 text (raises InputError naming the first bad byte)."""
    if len(data) > MAX_SCENE_BYTES:
        raise InputError(Problem(where, _too_large(len(data), "scene")))
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputError(
            Problem(where, f"is not UTF-8 text: byte {exc.start} (line {line}) is not valid UTF-8")
        ) from None


def _too_large(size: int, what: str) -> str:
    return f"is {size} bytes or more; a {what} may have at most {MAX_SCENE_BYTES} bytes"


# The "unrolled loop" form: runs of plain characters match as one repeat, so the engine
# keeps no mark per character (the form (?:[^"\\]|\\.)* took 460 MB for a 4 MB name).
_STRING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)


def json_nesting(text: str) -> int:
    """The deepest nesting of ``[``/``{`` in JSON text, strings skipped (linear time)."""
    raw = _STRING.sub(b'""', text.encode("utf-8", "surrogatepass"))
    codes = np.frombuffer(raw, dtype=np.uint8)
    step = (np.isin(codes, (ord("["), ord("{")))).astype(np.int32) - np.isin(
        codes, (ord("]"), ord("}"))
    ).astype(np.int32)
    return int(np.cumsum(step).max(initial=0))


def tree_problems(data: object) -> list[Problem]:
    """Problems of a decoded JSON tree that no later check may meet: depth and bad strings.

    Walks iteratively (no recursion), so any depth is safe to look at. A
    string (a key or a value) that is not valid Unicode, such as a lone
    surrogate ``"\\udcff"`` written as a JSON escape, cannot be shown or sent
    to a browser, so it is refused where it sits.
    """
    problems: list[Problem] = []
    stack: list[tuple[object, FieldPath]] = [(data, ())]
    while stack and len(problems) < 20:
        value, where = stack.pop()
        if len(where) > MAX_NESTING:
            problems.append(Problem(where[:MAX_NESTING], f"nests deeper than {MAX_NESTING}"))
            continue
        if isinstance(value, str):
            if not _encodable(value):
                problems.append(Problem(where, f"is not valid Unicode text: {excerpt(value)}"))
        elif isinstance(value, dict):
            for key, item in value.items():
                if isinstance(key, str) and not _encodable(key):
                    # Located by the key itself, written with escapes (it cannot be shown raw).
                    problems.append(
                        Problem((*where, excerpt(key)), "is a key that is not valid Unicode text")
                    )
                    continue
                stack.append((item, (*where, str(key))))
        elif isinstance(value, list):
            stack.extend((item, (*where, i)) for i, item in enumerate(value))
    return problems


def _encodable(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def limit_problems(values: dict[str, float | None], *, prefix: str = "limits.") -> list[Problem]:
    """Problems of motion limits outside :data:`LIMIT_RANGES` (None values are skipped).

    ``prefix`` names the fields: ``"limits."`` for a scene, ``"--"`` for the
    command line (``--v-max``).
    """
    problems = []
    for key, value in values.items():
        if value is None:
            continue
        low, high = LIMIT_RANGES[key]
        name = f"{prefix}{key.replace('_', '-') if prefix == '--' else key}"
        number = finite_float(value)
        if number is None:
            message = f"must be a finite number, got {excerpt(value)}"
        elif number <= 0:
            message = f"must be positive, got {excerpt(value)}"
        elif not low <= number <= high:
            message = f"must be from {low:g} to {high:g}, got {excerpt(value)}"
        else:
            continue
        problems.append(Problem(name, message))
    return problems


def min_plan_samples(length: float, *, v_max: float, a_max: float, period: float) -> float:
    """A lower bound on the samples of any rest-to-rest motion over ``length`` mm.

    The head is a joint point, so it holds v_max and a_max too: its fastest
    rest-to-rest motion is the trapezoid (or triangle) profile, of duration
    L / v + v / a when L >= v^2 / a and 2 sqrt(L / a) otherwise. May be inf.
    """
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        length, v, a, t = (np.float64(x) for x in (abs(length), v_max, a_max, period))
        duration = length / v + v / a if v * v / a <= length else 2.0 * np.sqrt(length / a)
        samples = duration / t
    return float(samples) if np.isfinite(samples) else math.inf


def plan_size_problems(
    length: float,
    *,
    v_max: float,
    a_max: float,
    period: float,
    n_links: int,
    staggered: bool = False,
) -> list[Problem]:
    """Problems of a plan that would need more samples than :data:`MAX_PLAN_SAMPLES`.

    Checked before planning, from :func:`min_plan_samples`, so that a tiny
    v_max, a_max or period is refused at once instead of running for hours.
    """
    samples = min_plan_samples(length, v_max=v_max, a_max=a_max, period=period)
    cap = plan_sample_cap(n_links, staggered=staggered)
    if samples <= cap:
        return []
    count = "infinitely many" if math.isinf(samples) else f"at least {math.ceil(samples)}"
    return [
        Problem(
            "limits",
            f"a motion over {length:.6g} mm with v_max {v_max:g} mm/s, a_max {a_max:g} mm/s^2 "
            f"and period {period:g} s needs {count} samples, more than the {cap} allowed "
            f"(raise v_max, a_max or period, or plan a shorter stretch)",
        )
    ]


def plan_sample_cap(n_links: int, *, staggered: bool = False) -> int:
    """Most control samples a plan of a robot of ``n_links`` links may have.

    The least of :data:`MAX_PLAN_SAMPLES`, :data:`MAX_PLAN_JOINT_POINTS` / (n_links + 1)
    and :data:`MAX_PLAN_WORK` / (n_links + 1)^2; with ``staggered`` cable holes also
    :data:`MAX_PLAN_STAGGER_WORK` / 12 / (n_links + 1)^2.
    """
    cap = min(
        MAX_PLAN_SAMPLES,
        MAX_PLAN_JOINT_POINTS // (n_links + 1),
        MAX_PLAN_WORK // (n_links + 1) ** 2,
    )
    if staggered:
        cap = min(cap, MAX_PLAN_STAGGER_WORK // 12 // (n_links + 1) ** 2)
    return max(1, cap)


def planned_samples_problems(
    samples: float, *, n_links: int, duration: float, staggered: bool = False
) -> list[Problem]:
    """Problems of a planned profile that needs more samples than :func:`plan_sample_cap`.

    :func:`plan_size_problems` bounds the samples from the head's own limits, before
    planning; the body's limits (a joint point, a cable) may slow the motion down far more
    (a long robot's kinks), which only the planned profile tells. Checked on the profile,
    before it is sampled and its samples evaluated.
    """
    cap = plan_sample_cap(n_links, staggered=staggered)
    if samples <= cap:
        return []
    count = "infinitely many" if not math.isfinite(samples) else f"{math.ceil(samples)}"
    return [
        Problem(
            "limits",
            f"the motion that holds every limit of the body ({n_links} links) takes "
            f"{duration:.6g} s, {count} samples, more than the {cap} allowed (raise the "
            "limits that slow it down -- the cables' and the drum's in robot.cables, "
            "a_max -- or plan a shorter stretch with --from and --to)",
        )
    ]


def plan_grid_problems(
    nodes: int, *, n_links: int, length: float, staggered: bool = False
) -> list[Problem]:
    """Problems of a plan whose path model exceeds :data:`MAX_PLAN_GRID_POINTS` joint points
    (and, with ``staggered`` cable holes, :data:`MAX_PLAN_STAGGER_WORK`)."""
    points = nodes * (n_links + 1)
    most = MAX_PLAN_GRID_POINTS // (n_links + 1)
    what = f"{nodes} head lengths x {n_links + 1} joint points = {points}"
    budget = MAX_PLAN_GRID_POINTS
    if staggered and nodes * (n_links + 1) ** 2 > MAX_PLAN_STAGGER_WORK:
        points = nodes * (n_links + 1) ** 2
        most = MAX_PLAN_STAGGER_WORK // (n_links + 1) ** 2
        what = f"{nodes} head lengths x {n_links + 1}^2 (staggered cable holes) = {points}"
        budget = MAX_PLAN_STAGGER_WORK
    if points <= budget:
        return []
    return [
        Problem(
            "path",
            f"a motion over {length:.6g} mm models the path on {what}, more than the "
            f"{budget} a plan may hold (at most {max(1, most)} head lengths for {n_links} "
            "links); plan a shorter stretch with --from and --to, or use fewer control "
            "points or links",
        )
    ]


def check_cost_problems(
    *, n_links: int, n_points: int, n_obstacles: int, n_heads: int, head_field: str = "--head"
) -> list[Problem]:
    """Problems of a ``check`` whose predicted cost exceeds the budget (before any work).

    The cost model: the holding region's pieces grow as n_links x control points
    (:data:`MAX_SWEEP`), the body's containment check as head lengths x n_links
    (:data:`MAX_CHECK_LINKS`) and its clearance check as that times the obstacles
    (:data:`MAX_CHECK_PAIRS`). Each bound keeps its part within a few tens of seconds
    and well under 1 GB on a 2-core machine; every product is monotone in each size.
    """
    problems = []
    sweep = n_links * n_points
    if sweep > MAX_SWEEP:
        problems.append(
            Problem(
                "path",
                f"{n_links} links x {n_points} control points = {sweep} exceeds the "
                f"{MAX_SWEEP} a safety check can hold in its region; use fewer control "
                f"points (at most {max(2, MAX_SWEEP // n_links)} for {n_links} links) "
                "or fewer links",
            )
        )
    links = n_heads * n_links
    if links > MAX_CHECK_LINKS:
        most = max(1, MAX_CHECK_LINKS // n_links)
        problems.append(
            Problem(
                head_field,
                f"{n_heads} head lengths x {n_links} links = {links} link positions exceeds "
                f"the {MAX_CHECK_LINKS} a check may look at; give at most {most} head "
                "lengths (a coarser --head step)",
            )
        )
    pairs = links * n_obstacles
    if pairs > MAX_CHECK_PAIRS:
        most = max(1, MAX_CHECK_PAIRS // max(1, n_links * n_obstacles))
        problems.append(
            Problem(
                "obstacles",
                f"{n_heads} head lengths x {n_links} links x {n_obstacles} obstacles = "
                f"{pairs} exceeds the {MAX_CHECK_PAIRS} pairs a check may measure; use "
                f"fewer obstacles or at most {most} head lengths (a coarser --head step)",
            )
        )
    return problems


def region_mesh_problems(n_cores: int, mesh_triangles: int) -> list[Problem]:
    """Problems of a region check against meshes predicted beyond :data:`MAX_REGION_MESH_PAIRS`."""
    pairs = n_cores * mesh_triangles
    if pairs <= MAX_REGION_MESH_PAIRS:
        return []
    most = MAX_REGION_MESH_PAIRS // max(1, n_cores)
    return [
        Problem(
            "obstacles",
            f"the safety region's {n_cores} pieces x {mesh_triangles} mesh triangles = "
            f"{pairs} exceeds the {MAX_REGION_MESH_PAIRS} pairs a check may measure; use "
            f"meshes of at most {most} triangles in all, or fewer control points",
        )
    ]


def max_heads(n_links: int) -> int:
    """Most head lengths one solve may ask for with ``n_links`` links (a joint-point budget)."""
    return max(1, min(MAX_HEAD_LENGTHS, MAX_JOINT_SAMPLES // (n_links + 1)))


__all__ = [
    "EXCERPT_CHARS",
    "LIMIT_RANGES",
    "MAX_CHECK_LINKS",
    "MAX_CHECK_PAIRS",
    "MAX_CONTROL_POINTS",
    "MAX_COORDINATE",
    "MAX_HEAD_LENGTHS",
    "MAX_JOINT_SAMPLES",
    "MAX_MESH_TRIANGLES",
    "MAX_NESTING",
    "MAX_N_LINKS",
    "MAX_OBSTACLES",
    "MAX_PLAN_GRID_POINTS",
    "MAX_PLAN_JOINT_POINTS",
    "MAX_PLAN_SAMPLES",
    "MAX_PLAN_STAGGER_WORK",
    "MAX_PLAN_WORK",
    "MAX_REGION_MESH_PAIRS",
    "MAX_SCENE_BYTES",
    "MAX_SWEEP",
    "check_cost_problems",
    "decode_text",
    "excerpt",
    "finite_float",
    "max_heads",
    "json_nesting",
    "limit_problems",
    "min_plan_samples",
    "plan_grid_problems",
    "plan_sample_cap",
    "plan_size_problems",
    "planned_samples_problems",
    "read_text_file",
    "region_mesh_problems",
    "tree_problems",
]
