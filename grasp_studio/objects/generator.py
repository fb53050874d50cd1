"""Parametric, labelled objects: the paper's five categories and never-seen ones.

Each object is a concatenation of closed (watertight) parts — lathed bodies, swept tubes, boxes
and extruded strips — and each part is graspable or not, as the paper's dataset labels it
(checked against where the dataset's labelled voxels lie): mug → handle, knife → handle,
guitar → neck, chair → top rail and the back posts above the seat, lamp → the lower-middle part
of the stem (clear of base and shade). Never-seen categories follow the same rule (where a
person holds it): pan, hammer, spatula and screwdriver → handle, bottle → neck, cup (no handle)
→ the side wall.

Orientation follows the dataset: resting on the table, z up; knives and guitars lie flat with
their long axis along y (every dataset knife, half the guitars). Every random choice comes from
``numpy.random.default_rng(seed)``, so a (category, seed) pair always gives the same object.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from grasp_studio.objects.records import (
    KNOWN_CATEGORIES,
    NOVEL_CATEGORIES,
    GraspObject,
    ObjectLoadError,
    physical_size,
    to_resting_frame,
)


@dataclass(frozen=True)
class Part:
    """One closed piece of a generated object."""

    name: str
    mesh: trimesh.Trimesh
    graspable: bool


def _lathe(profile: list[tuple[float, float]], sections: int = 40) -> trimesh.Trimesh:
    """Solid of revolution about z of a closed (radius, z) profile (a closed solid)."""
    return trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=sections)


def _box(
    extents: tuple[float, float, float], centre: tuple[float, float, float]
) -> trimesh.Trimesh:
    return trimesh.creation.box(
        extents=extents, transform=trimesh.transformations.translation_matrix(centre)
    )


def _tube(path: np.ndarray, radius: float | np.ndarray, sections: int = 16) -> trimesh.Trimesh:
    """A closed tube (capped ends) of circular cross-section swept along a polyline.

    Frames are parallel-transported along the path so the tube does not twist.
    """
    path = np.asarray(path, dtype=np.float64)
    radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(path),))
    tangents = np.gradient(path, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    helper = np.array([0.0, 0.0, 1.0]) if abs(tangents[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    normal = np.cross(tangents[0], helper)
    normal /= np.linalg.norm(normal)
    angles = np.linspace(0.0, 2.0 * np.pi, sections, endpoint=False)
    rings = []
    for point, tangent, r in zip(path, tangents, radii, strict=True):
        normal = normal - tangent * (normal @ tangent)
        normal /= np.linalg.norm(normal)
        binormal = np.cross(tangent, normal)
        rings.append(
            point + r * (np.cos(angles)[:, None] * normal + np.sin(angles)[:, None] * binormal)
        )
    vertices = np.concatenate([np.concatenate(rings), path[[0, -1]]])
    n, s = len(path), sections
    faces = []
    for i in range(n - 1):
        for j in range(s):
            a, b = i * s + j, i * s + (j + 1) % s
            faces += [[a, b, b + s], [a, b + s, a + s]]
    start, end = n * s, n * s + 1
    for j in range(s):
        faces.append([start, (j + 1) % s, j])
        faces.append([end, (n - 1) * s + j, (n - 1) * s + (j + 1) % s])
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.asarray(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _strip(
    u: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    z_low: np.ndarray | float,
    z_high: np.ndarray | float,
) -> trimesh.Trimesh:
    """A closed slab lying along y: at ``y = u[i]`` it spans x ∈ [low, high], z ∈ [z_low, z_high].

    Used for flat shapes (blades, guitar bodies, spatula heads) given by their outline.
    """
    u = np.asarray(u, dtype=np.float64)
    n = len(u)
    zl = np.broadcast_to(z_low, (n,))
    zh = np.broadcast_to(z_high, (n,))
    # Four corners per station: (low, zl), (high, zl), (high, zh), (low, zh).
    corners = np.stack(
        [
            np.stack([low, u, zl], axis=1),
            np.stack([high, u, zl], axis=1),
            np.stack([high, u, zh], axis=1),
            np.stack([low, u, zh], axis=1),
        ],
        axis=1,
    )
    vertices = corners.reshape(-1, 3)
    faces = []
    for i in range(n - 1):
        for j in range(4):
            a, b = 4 * i + j, 4 * i + (j + 1) % 4
            faces += [[a, b + 4, b], [a, a + 4, b + 4]]
    last = 4 * (n - 1)
    faces += [[0, 1, 2], [0, 2, 3], [last, last + 2, last + 1], [last, last + 3, last + 2]]
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.asarray(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _handle_path(
    rng: np.random.Generator,
    wall: tuple[float, float],
    z_span: tuple[float, float],
    reach: float,
    inset: float,
) -> np.ndarray:
    """A mug handle: a superellipse arc from the wall out to ``+x`` and back.

    Args:
        rng: Variation source (the arc's squareness).
        wall: Outer wall radius at the two ends (the wall may taper).
        z_span: Heights of the two ends.
        reach: How far the handle stands out of the wall.
        inset: How deep the ends sit inside the wall, so that the handle is attached without
            poking into the mug's cavity.
    """
    exponent = rng.choice([2.0, 3.0, 5.0])  # round, rounded, D-shaped
    theta = np.linspace(0.0, np.pi, 24)
    c, s = np.cos(theta), np.sin(theta)
    bulge = np.sign(s) * np.abs(s) ** (2.0 / exponent)
    height = np.sign(c) * np.abs(c) ** (2.0 / exponent)
    z = (z_span[0] + z_span[1]) / 2.0 - (z_span[1] - z_span[0]) / 2.0 * height
    wall_x = np.interp(z, z_span, wall)
    x = wall_x - inset + (reach + inset) * bulge
    return np.stack([x, np.zeros_like(x), z], axis=1)


def _mug(rng: np.random.Generator) -> list[Part]:
    radius = rng.uniform(0.032, 0.045)
    height = rng.uniform(0.075, 0.11)
    wall = rng.uniform(0.003, 0.006)
    taper = rng.uniform(0.85, 1.1)  # top radius / bottom radius
    top = radius * taper
    bottom_thickness = rng.uniform(0.005, 0.01)
    profile = [
        (0.0, 0.0),
        (radius, 0.0),
        (top, height),
        (top - wall, height),
        (radius - wall, bottom_thickness),
        (0.0, bottom_thickness),
    ]
    body = _lathe(profile)
    z_span = (height * rng.uniform(0.15, 0.3), height * rng.uniform(0.75, 0.9))
    wall_at = (
        radius + (top - radius) * z_span[0] / height,
        radius + (top - radius) * z_span[1] / height,
    )
    reach = rng.uniform(0.022, 0.035)
    path = _handle_path(rng, wall_at, z_span, reach, inset=0.6 * wall)
    handle = _tube(path, rng.uniform(0.003, 0.0055))
    return [Part("body", body, False), Part("handle", handle, True)]


def _chair(rng: np.random.Generator) -> list[Part]:
    width = rng.uniform(0.4, 0.5)
    depth = width * rng.uniform(0.85, 1.1)
    seat_z = rng.uniform(0.42, 0.5)
    seat_t = rng.uniform(0.03, 0.06)
    back_h = rng.uniform(0.42, 0.6)
    leg = rng.uniform(0.025, 0.045)
    post = rng.uniform(0.025, 0.04)
    rail_h = rng.uniform(0.04, 0.07)
    parts = [Part("seat", _box((width, depth, seat_t), (0, 0, seat_z - seat_t / 2)), False)]
    legs = int(rng.choice([3, 4, 4, 4, 5]))
    if legs == 4:
        feet = [
            (sx * (width / 2 - leg), sy * (depth / 2 - leg)) for sx in (-1, 1) for sy in (-1, 1)
        ]
    else:  # a pedestal-like star of legs
        angles = np.linspace(0, 2 * np.pi, legs, endpoint=False) + rng.uniform(0, np.pi)
        feet = [(0.45 * width * np.cos(a), 0.45 * depth * np.sin(a)) for a in angles]
    for i, (x, y) in enumerate(feet):
        parts.append(
            Part(f"leg{i}", _box((leg, leg, seat_z - seat_t), (x, y, (seat_z - seat_t) / 2)), False)
        )
    back_y = depth / 2 - post / 2  # the back at +y, as in most dataset chairs
    top_z = seat_z + back_h
    # Posts below the grasp band are not graspable; above it (and the top rail) they are.
    band = rail_h + back_h * rng.uniform(0.5, 0.8)
    for i, x in enumerate((-width / 2 + post / 2, width / 2 - post / 2)):
        lower_h = back_h - band
        parts.append(
            Part(f"post{i}", _box((post, post, lower_h), (x, back_y, seat_z + lower_h / 2)), False)
        )
        parts.append(
            Part(
                f"post{i}_top",
                _box(
                    (post, post, band - rail_h), (x, back_y, top_z - rail_h - (band - rail_h) / 2)
                ),
                True,
            )
        )
    parts.append(
        Part("top_rail", _box((width, post, rail_h), (0, back_y, top_z - rail_h / 2)), True)
    )
    style = rng.choice(["panel", "slats", "open"])
    inner = width - 2 * post
    if style == "panel":
        panel_h = (back_h - band) * rng.uniform(0.5, 0.9)
        parts.append(
            Part(
                "back_panel",
                _box(
                    (inner, post * 0.6, panel_h), (0, back_y, seat_z + back_h - band - panel_h / 2)
                ),
                False,
            )
        )
    elif style == "slats":
        for i, x in enumerate(
            np.linspace(-inner / 2, inner / 2, int(rng.integers(2, 5)) + 2)[1:-1]
        ):
            parts.append(
                Part(
                    f"slat{i}",
                    _box(
                        (post * 0.6, post * 0.6, back_h - band),
                        (x, back_y, seat_z + (back_h - band) / 2),
                    ),
                    False,
                )
            )
    return parts


def _lamp(rng: np.random.Generator) -> list[Part]:
    base_r = rng.uniform(0.07, 0.12)
    base_h = rng.uniform(0.015, 0.04)
    stem_r = rng.uniform(0.008, 0.016)
    stem_h = rng.uniform(0.25, 0.45)
    shade_h = rng.uniform(0.12, 0.22)
    shade_bottom = rng.uniform(0.08, 0.13)
    shade_top = shade_bottom * rng.uniform(0.45, 0.9)
    wall = 0.006
    base = _lathe([(0, 0), (base_r, 0), (base_r * rng.uniform(0.7, 1.0), base_h), (0, base_h)])
    # The stem runs from inside the base to inside the shade (overlap keeps it attached). As in
    # the dataset, the graspable band is its lower-middle part, clear of base and shade.
    grip_low = base_h + stem_h * rng.uniform(0.05, 0.15)
    grip_high = base_h + stem_h * rng.uniform(0.7, 0.9)
    heights = [base_h * 0.5, grip_low, grip_high, base_h + stem_h]
    stems = [
        Part(name, _tube(np.array([[0.0, 0.0, z0], [0.0, 0.0, z1]]), stem_r), graspable)
        for name, graspable, z0, z1 in zip(
            ("stem_low", "stem", "stem_high"),
            (False, True, False),
            heights[:-1],
            heights[1:],
            strict=True,
        )
    ]
    shade_z = base_h + stem_h - 0.2 * shade_h
    shade = _lathe(
        [
            (0, shade_z + shade_h * 0.2),
            (shade_bottom - wall, shade_z),
            (shade_bottom, shade_z),
            (shade_top, shade_z + shade_h),
            (0, shade_z + shade_h),
        ]
    )
    parts = [Part("base", base, False), *stems, Part("shade", shade, False)]
    if rng.random() < 0.4:  # a knob or finial on top
        top = shade_z + shade_h
        parts.append(
            Part(
                "finial",
                _tube(np.array([[0, 0, top - 0.01], [0, 0, top + 0.03]]), stem_r * 1.3),
                False,
            )
        )
    return parts


def _knife(rng: np.random.Generator) -> list[Part]:
    handle_l = rng.uniform(0.09, 0.13)
    blade_l = handle_l * rng.uniform(1.2, 2.0)
    blade_w = rng.uniform(0.018, 0.045)
    handle_w = rng.uniform(0.016, 0.026)
    handle_t = rng.uniform(0.01, 0.016)
    blade_t = rng.uniform(0.002, 0.004)
    u = np.linspace(0.0, handle_l, 12)
    rounding = np.sqrt(np.clip(1.0 - ((u - handle_l / 2) / (handle_l / 2 + 1e-3)) ** 8, 0.05, 1.0))
    half = handle_w / 2 * rounding
    handle = _strip(u, -half, half, -handle_t / 2 * rounding, handle_t / 2 * rounding)
    v = np.linspace(0.0, 1.0, 24)
    # The edge curves up to the spine (pointed), both curve in (round), or it stays straight.
    tip = rng.choice(["pointed", "round", "cleaver"])
    spine = np.full_like(v, blade_w / 2)
    edge = -blade_w / 2 * (np.sqrt(1 - v**2.5) if tip != "cleaver" else np.ones_like(v))
    if tip == "round":
        spine = blade_w / 2 * np.sqrt(1 - v**6)
    low, high = np.minimum(edge, spine - 1e-4), spine
    blade = _strip(handle_l * 0.95 + v * blade_l, low, high, -blade_t / 2, blade_t / 2)
    return [Part("handle", handle, True), Part("blade", blade, False)]


def _guitar(rng: np.random.Generator) -> list[Part]:
    body_l = rng.uniform(0.42, 0.52)
    lower_w = body_l * rng.uniform(0.68, 0.8)
    upper_w = lower_w * rng.uniform(0.7, 0.85)
    waist_w = upper_w * rng.uniform(0.75, 0.9)
    thickness = rng.uniform(0.05, 0.08)
    u = np.linspace(0.0, body_l, 40)
    t = u / body_l
    # Figure-eight outline: lower bout, waist, upper bout (sum of two smooth bumps).
    outline = lower_w / 2 * np.sqrt(np.clip(1 - ((t - 0.3) / 0.32) ** 2, 0, 1))
    outline = np.maximum(
        outline, upper_w / 2 * np.sqrt(np.clip(1 - ((t - 0.76) / 0.25) ** 2, 0, 1))
    )
    outline = np.maximum(
        outline, waist_w / 2 * np.sqrt(np.clip(1 - ((t - 0.55) / 0.45) ** 2, 0, 1))
    )
    outline = np.maximum(outline, 0.004)
    body = _strip(u, -outline, outline, 0.0, thickness)
    neck_l = body_l * rng.uniform(0.8, 1.0)
    neck_w = rng.uniform(0.05, 0.065)
    neck_t = rng.uniform(0.025, 0.035)
    neck_z = thickness - neck_t / 2
    neck = _box((neck_w, neck_l + 0.02, neck_t), (0, body_l + neck_l / 2 - 0.01, neck_z))
    head_l = rng.uniform(0.1, 0.15)
    head = _box(
        (neck_w * 1.5, head_l, neck_t * 0.8), (0, body_l + neck_l + head_l / 2 - 0.005, neck_z)
    )
    # The neck is where a hand holds it; the dataset mostly leaves the headstock unlabelled.
    return [Part("body", body, False), Part("neck", neck, True), Part("headstock", head, False)]


def _pan(rng: np.random.Generator) -> list[Part]:
    radius = rng.uniform(0.1, 0.14)
    depth = rng.uniform(0.03, 0.06)
    wall = 0.004
    flare = rng.uniform(1.05, 1.2)
    body = _lathe(
        [
            (0, 0),
            (radius, 0),
            (radius * flare, depth),
            (radius * flare - wall, depth),
            (radius - wall, wall),
            (0, wall),
        ]
    )
    handle_l = radius * rng.uniform(1.1, 1.5)
    rise = rng.uniform(0.0, 0.4)
    u = np.linspace(0, 1, 8)
    path = np.stack(
        [
            radius * flare * 0.9 + u * handle_l,
            np.zeros_like(u),
            depth * 0.7 + u * handle_l * rise * 0.3,
        ],
        axis=1,
    )
    return [Part("pan", body, False), Part("handle", _tube(path, rng.uniform(0.008, 0.012)), True)]


def _hammer(rng: np.random.Generator) -> list[Part]:
    handle_l = rng.uniform(0.26, 0.32)
    handle_r = rng.uniform(0.011, 0.016)
    head_l = rng.uniform(0.09, 0.13)
    head_w = rng.uniform(0.022, 0.032)
    handle = _tube(np.array([[0, 0, 0], [0, handle_l, 0]], dtype=float), handle_r)
    # Lying on the table: the head's long axis is horizontal, across the handle.
    head = _box((head_l, head_w * 1.2, head_w), (0, handle_l - head_w * 0.4, 0))
    return [Part("handle", handle, True), Part("head", head, False)]


def _bottle(rng: np.random.Generator) -> list[Part]:
    radius = rng.uniform(0.03, 0.045)
    body_h = rng.uniform(0.13, 0.18)
    shoulder = rng.uniform(0.03, 0.05)
    neck_r = rng.uniform(0.011, 0.016)
    neck_h = rng.uniform(0.04, 0.07)
    body = _lathe(
        [(0, 0), (radius, 0), (radius, body_h), (neck_r, body_h + shoulder), (0, body_h + shoulder)]
    )
    top = body_h + shoulder
    neck = _lathe(
        [
            (0, top - 0.005),
            (neck_r, top - 0.005),
            (neck_r, top + neck_h),
            (neck_r * 1.15, top + neck_h),
            (neck_r * 1.15, top + neck_h + 0.01),
            (0, top + neck_h + 0.01),
        ]
    )
    return [Part("body", body, False), Part("neck", neck, True)]


def _spatula(rng: np.random.Generator) -> list[Part]:
    handle_l = rng.uniform(0.16, 0.2)
    handle_r = rng.uniform(0.008, 0.012)
    head_l = rng.uniform(0.08, 0.11)
    head_w = rng.uniform(0.06, 0.09)
    handle = _tube(np.array([[0, 0, handle_r], [0, handle_l, handle_r]], dtype=float), handle_r)
    u = np.linspace(0, head_l, 10)
    half = head_w / 2 * (0.5 + 0.5 * np.sqrt(u / head_l))
    head = _strip(handle_l - 0.01 + u, -half, half, 0.0, 0.003)
    return [Part("handle", handle, True), Part("head", head, False)]


def _cup(rng: np.random.Generator) -> list[Part]:
    radius = rng.uniform(0.028, 0.038)
    height = rng.uniform(0.08, 0.11)
    top = radius * rng.uniform(1.1, 1.35)
    wall = 0.003
    # The side wall is a closed ring (its profile does not touch the axis); the base overlaps it.
    ring = [
        (radius - wall, 0.0),
        (radius, 0.0),
        (top, height),
        (top - wall, height),
        (radius - wall, 0.0),
    ]
    base = [(0.0, 0.0), (radius - wall / 2, 0.0), (radius - wall / 2, wall), (0.0, wall)]
    return [Part("base", _lathe(base), False), Part("wall", _lathe(ring), True)]


def _screwdriver(rng: np.random.Generator) -> list[Part]:
    handle_l = rng.uniform(0.08, 0.11)
    handle_r = rng.uniform(0.012, 0.017)
    shaft_l = rng.uniform(0.07, 0.12)
    u = np.linspace(0, handle_l, 10)
    radii = handle_r * (0.8 + 0.2 * np.sin(np.pi * u / handle_l))
    handle = _tube(np.stack([np.zeros_like(u), u, np.zeros_like(u)], axis=1), radii)
    shaft = _tube(
        np.array([[0, handle_l - 0.01, 0], [0, handle_l + shaft_l, 0]]),
        rng.uniform(0.0025, 0.004),
        sections=10,
    )
    return [Part("handle", handle, True), Part("shaft", shaft, False)]


_BUILDERS: dict[str, Callable[[np.random.Generator], list[Part]]] = {
    "mug": _mug,
    "chair": _chair,
    "knife": _knife,
    "guitar": _guitar,
    "lamp": _lamp,
    "pan": _pan,
    "hammer": _hammer,
    "bottle": _bottle,
    "spatula": _spatula,
    "cup": _cup,
    "screwdriver": _screwdriver,
}
GENERATED_CATEGORIES: tuple[str, ...] = KNOWN_CATEGORIES + NOVEL_CATEGORIES


def generate_parts(category: str, seed: int) -> list[Part]:
    """The labelled parts of a generated object, in builder units (not yet scaled or placed)."""
    if category not in _BUILDERS:
        raise ObjectLoadError(
            f"no generator for category {category!r}; choose one of {', '.join(_BUILDERS)}"
        )
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ObjectLoadError(f"seed must be a non-negative integer, got {seed!r}")
    return _BUILDERS[category](np.random.default_rng([seed, GENERATED_CATEGORIES.index(category)]))


def generate_object(category: str, seed: int, *, size: float | None = None) -> GraspObject:
    """A labelled parametric object of ``category``, the same for the same ``seed``.

    Args:
        category: One of :data:`KNOWN_CATEGORIES` or :data:`NOVEL_CATEGORIES`.
        seed: Variation seed (proportions, handle shape, leg count ...).
        size: Longest side in metres (default: :data:`DEFAULT_SIZES` of the category).

    Returns:
        A mesh object in the resting frame with ``face_labels`` (graspable parts) and
        ``part_names`` (one per face).

    Raises:
        ObjectLoadError: unknown category, negative seed or a size that is not positive.
    """
    parts = generate_parts(category, seed)
    mesh = trimesh.util.concatenate([p.mesh for p in parts])
    assert isinstance(mesh, trimesh.Trimesh)  # meshes concatenate to one mesh
    face_labels = np.concatenate([np.full(len(p.mesh.faces), p.graspable) for p in parts])
    part_names = tuple(name for p in parts for name in [p.name] * len(p.mesh.faces))
    object_size = physical_size(category, math.nan, override=size)
    mesh.vertices = to_resting_frame(mesh.vertices, object_size)
    return GraspObject(
        name=f"{category}-{seed:04d}",
        category=category,
        mesh=mesh,
        points=None,
        face_labels=face_labels,
        point_labels=None,
        size=object_size,
        source=f"generated:{category}:{seed}",
        part_names=part_names,
    )
