"""Build the spacecraft model shown by the viewer: ``assets/spacecraft.glb``.

Run ``.venv/bin/python assets/build_spacecraft.py [OUT.glb]`` (default: ``spacecraft.glb`` beside
this script). The committed GLB is the output of this script, so the app needs no build step.

Geometry, in BODY axes (metres), each part a closed (watertight) triangle mesh with one uniform
vertex colour so the parts stay readable in the viewer:

==================  ===========================================================================
part                placement
==================  ===========================================================================
``bus``             box 1.2 (x) by 1.0 (y) by 1.4 (z), gold foil
``boom_+y/-y``      grey cylinders along body **±y**, from the bus side walls out 0.5 m
``solar_panel_+y``  blue panels spanning body **±y** (2.4 m long, 1.0 m wide along x, 3 cm thick
``solar_panel_-y``  along z); the cell side faces ±z
``antenna_mast``    grey cylinder on the **+z** face
``antenna_dish``    white paraboloid shell (radius 0.45 m, focal length 0.3 m) whose boresight
                    points along body **+z**
``antenna_feed``    feed strut and horn on the dish axis, near its focus
``thruster``        dark-grey throat and nozzle on the **-z** face, exhaust along -z
``star_tracker``    black baffle on the **-x** face, boresight along body -x
==================  ===========================================================================

So: solar-array axis = body y, antenna boresight = body +z, main thruster = body -z, star tracker
looks along -x. Body x is the panels' width direction.

Frame origin: the whole model is translated so that its centre of mass (uniform density, trimesh
mass properties, the same computation as the viewer's "inertia from mesh") is at the origin. That
shift is under a centimetre (mostly along z: the dish sits further out than the nozzle), so the
extents are approximately x in [-0.80, 0.60], y in [-3.40, 3.40], z in [-0.99, 1.27] m; the exact
bounds are :func:`documented_bounds`.

Determinism: every vertex is computed from the constants below with fixed section counts, parts
are added in a fixed order, and the GLB export has no timestamps, so re-running the script
reproduces the committed file byte for byte on the same trimesh version (and the same vertices on
any version).
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "spacecraft.glb"

# Dimensions [m].
BUS_SIZE = (1.2, 1.0, 1.4)  # x, y, z
BOOM_RADIUS = 0.03
BOOM_LENGTH = 0.5
PANEL_LENGTH = 2.4  # along y
PANEL_WIDTH = 1.0  # along x
PANEL_THICKNESS = 0.03  # along z
MAST_RADIUS = 0.04
MAST_LENGTH = 0.25
DISH_RADIUS = 0.45
DISH_FOCAL_LENGTH = 0.3
DISH_THICKNESS = 0.02
FEED_STRUT_RADIUS = 0.012
FEED_HORN_RADIUS = 0.045
FEED_HORN_LENGTH = 0.06
THROAT_RADIUS = 0.06
THROAT_LENGTH = 0.06
NOZZLE_EXIT_RADIUS = 0.16
NOZZLE_LENGTH = 0.22
NOZZLE_WALL = 0.015
TRACKER_RADIUS = 0.07
TRACKER_LENGTH = 0.2
TRACKER_POSITION_YZ = (0.25, 0.4)
SECTIONS = 48  # segments around each body of revolution

# Part colours, RGBA 0-255.
GOLD = (212, 175, 55, 255)
PANEL_BLUE = (28, 52, 135, 255)
GREY = (150, 150, 155, 255)
WHITE = (235, 235, 235, 255)
DARK_GREY = (70, 70, 75, 255)
BLACK = (25, 25, 28, 255)

__all__ = [
    "PART_NAMES",
    "build_parts",
    "build_scene",
    "documented_bounds",
    "main",
    "with_matte_material",
    "write_glb",
]

PART_NAMES = (
    "bus",
    "boom_+y",
    "boom_-y",
    "solar_panel_+y",
    "solar_panel_-y",
    "antenna_mast",
    "antenna_dish",
    "antenna_feed_strut",
    "antenna_feed_horn",
    "thruster_throat",
    "thruster_nozzle",
    "star_tracker",
)


def _cylinder_z(radius: float, z0: float, z1: float) -> trimesh.Trimesh:
    """Closed cylinder on the z axis between heights z0 < z1."""
    return trimesh.creation.cylinder(
        radius=radius, segment=[[0, 0, z0], [0, 0, z1]], sections=SECTIONS
    )


def _revolve_z(profile: np.ndarray) -> trimesh.Trimesh:
    """Solid of revolution about z of a closed counter-clockwise (r, z) profile."""
    mesh = trimesh.creation.revolve(profile, sections=SECTIONS)
    mesh.merge_vertices()
    return mesh


def _dish(z_vertex: float) -> trimesh.Trimesh:
    """Paraboloid shell z = z_vertex + r^2 / (4 f), thickness along z, opening towards +z."""
    r = np.linspace(0.0, DISH_RADIUS, 13)
    back = z_vertex + r**2 / (4.0 * DISH_FOCAL_LENGTH)
    front = back + DISH_THICKNESS
    # Counter-clockwise in the (r, z) half-plane: out along the back, in along the front.
    profile = np.concatenate(
        [np.column_stack([r, back]), np.column_stack([r[::-1], front[::-1]])], axis=0
    )
    return _revolve_z(profile)


def _nozzle(z_top: float) -> trimesh.Trimesh:
    """Bell-ish conical nozzle hanging below z_top, as a thick-walled solid of revolution."""
    z_exit = z_top - NOZZLE_LENGTH
    inner_top = THROAT_RADIUS - NOZZLE_WALL
    profile = np.array(
        [
            [inner_top, z_top],
            [inner_top + (NOZZLE_EXIT_RADIUS - THROAT_RADIUS), z_exit],
            [NOZZLE_EXIT_RADIUS, z_exit],
            [THROAT_RADIUS, z_top],
            [inner_top, z_top],  # closed profile -> closed surface
        ]
    )
    # Counter-clockwise in (r, z): inner wall down, across the lip, outer wall up, across the top.
    return _revolve_z(profile)


def _colour(mesh: trimesh.Trimesh, rgba: tuple[int, int, int, int]) -> trimesh.Trimesh:
    mesh.visual = trimesh.visual.ColorVisuals(
        mesh, vertex_colors=np.tile(np.asarray(rgba, dtype=np.uint8), (len(mesh.vertices), 1))
    )
    return mesh


def _design_parts() -> dict[str, trimesh.Trimesh]:
    """All parts in design coordinates (bus centred at the origin), before the COM shift."""
    bx, by, bz = (s / 2.0 for s in BUS_SIZE)
    parts: dict[str, trimesh.Trimesh] = {}
    parts["bus"] = _colour(trimesh.creation.box(extents=BUS_SIZE), GOLD)

    for sign, tag in ((1.0, "+y"), (-1.0, "-y")):
        y0, y1 = sign * by, sign * (by + BOOM_LENGTH)
        boom = trimesh.creation.cylinder(
            radius=BOOM_RADIUS, segment=[[0, y0, 0], [0, y1, 0]], sections=SECTIONS
        )
        parts[f"boom_{tag}"] = _colour(boom, GREY)
        yc = sign * (by + BOOM_LENGTH + PANEL_LENGTH / 2.0)
        panel = trimesh.creation.box(
            extents=(PANEL_WIDTH, PANEL_LENGTH, PANEL_THICKNESS),
            transform=trimesh.transformations.translation_matrix([0.0, yc, 0.0]),
        )
        parts[f"solar_panel_{tag}"] = _colour(panel, PANEL_BLUE)

    z_mast_top = bz + MAST_LENGTH
    parts["antenna_mast"] = _colour(_cylinder_z(MAST_RADIUS, bz, z_mast_top), GREY)
    parts["antenna_dish"] = _colour(_dish(z_mast_top), WHITE)
    z_dish_front = z_mast_top + DISH_THICKNESS
    z_focus = z_mast_top + DISH_FOCAL_LENGTH
    z_horn0 = z_focus - FEED_HORN_LENGTH / 2.0
    parts["antenna_feed_strut"] = _colour(
        _cylinder_z(FEED_STRUT_RADIUS, z_dish_front, z_horn0), GREY
    )
    parts["antenna_feed_horn"] = _colour(
        _cylinder_z(FEED_HORN_RADIUS, z_horn0, z_horn0 + FEED_HORN_LENGTH), DARK_GREY
    )

    z_throat = -bz - THROAT_LENGTH
    parts["thruster_throat"] = _colour(_cylinder_z(THROAT_RADIUS, z_throat, -bz), DARK_GREY)
    parts["thruster_nozzle"] = _colour(_nozzle(z_throat), DARK_GREY)

    ty, tz = TRACKER_POSITION_YZ
    tracker = trimesh.creation.cylinder(
        radius=TRACKER_RADIUS,
        segment=[[-bx, ty, tz], [-bx - TRACKER_LENGTH, ty, tz]],
        sections=SECTIONS,
    )
    parts["star_tracker"] = _colour(tracker, BLACK)
    return {name: parts[name] for name in PART_NAMES}


def build_parts() -> dict[str, trimesh.Trimesh]:
    """The spacecraft's parts in body axes [m], shifted so the uniform-density COM is the origin.

    Returns a dict ``name -> Trimesh`` in :data:`PART_NAMES` order; each part is watertight and
    carries uniform RGBA vertex colours.
    """
    parts = _design_parts()
    com = _combined(parts).center_mass
    shift = trimesh.transformations.translation_matrix(-com)
    for mesh in parts.values():
        mesh.apply_transform(shift)
    return parts


def _combined(parts: dict[str, trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.util.concatenate(list(parts.values()))


def build_scene() -> trimesh.Scene:
    """A trimesh Scene with one named node per part (identity transforms, body axes)."""
    scene = trimesh.Scene()
    for name, mesh in build_parts().items():
        scene.add_geometry(mesh, geom_name=name, node_name=name)
    return scene


def documented_bounds() -> np.ndarray:
    """Axis-aligned bounds ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` of the model [m].

    Computed from the constants alone (no mesh): the bus, the panel tips, the feed horn top, the
    nozzle exit and the star tracker, all shifted by the COM offset.
    """
    bx, by, bz = (s / 2.0 for s in BUS_SIZE)
    y_tip = by + BOOM_LENGTH + PANEL_LENGTH
    z_top = bz + MAST_LENGTH + DISH_FOCAL_LENGTH + FEED_HORN_LENGTH / 2.0
    z_dish_rim = bz + MAST_LENGTH + DISH_RADIUS**2 / (4 * DISH_FOCAL_LENGTH) + DISH_THICKNESS
    z_bottom = -bz - THROAT_LENGTH - NOZZLE_LENGTH
    lo = np.array([-bx - TRACKER_LENGTH, -y_tip, z_bottom])
    hi = np.array([max(bx, PANEL_WIDTH / 2, DISH_RADIUS), y_tip, max(z_top, z_dish_rim)])
    com = _combined(_design_parts()).center_mass
    return np.stack([lo, hi]) - com


#: The one material every part uses: rough and non-metallic, so the vertex colours shade as
#: diffuse surfaces. Without a material a glTF viewer applies the specification's default
#: (metallic 1, roughness 1), which reflects only its surroundings: with the viewer's lighting
#: (no environment map, viewer/scene/lighting.py) the parts away from the key light go black.
MATTE = {
    "name": "matte",
    "pbrMetallicRoughness": {
        "baseColorFactor": [1.0, 1.0, 1.0, 1.0],
        "metallicFactor": 0.0,
        "roughnessFactor": 0.8,
    },
}


def with_matte_material(glb: bytes) -> bytes:
    """``glb`` with :data:`MATTE` as the material of every primitive (the binary chunk as is).

    A GLB is a 12-byte header, a JSON chunk padded with spaces to 4 bytes, then the binary
    chunk (glTF 2.0 specification, section "GLB File Format Specification").
    """
    magic, version, _length = struct.unpack_from("<4sII", glb, 0)
    json_len, json_type = struct.unpack_from("<I4s", glb, 12)
    if magic != b"glTF" or version != 2 or json_type != b"JSON":
        raise ValueError("not a glTF 2.0 binary with a leading JSON chunk")
    doc = json.loads(glb[20 : 20 + json_len])
    doc["materials"] = [MATTE]
    for mesh in doc["meshes"]:
        for primitive in mesh["primitives"]:
            primitive["material"] = 0
    text = json.dumps(doc, separators=(",", ":"), sort_keys=True).encode()
    text += b" " * (-len(text) % 4)
    rest = glb[20 + json_len :]
    header = struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(text) + len(rest))
    return header + struct.pack("<I4s", len(text), b"JSON") + text + rest


def write_glb(out: str | Path = DEFAULT_OUT) -> Path:
    """Export :func:`build_scene` as binary glTF to ``out``, atomically."""
    from attitude_lab.propagation.io import atomic_write

    data = with_matte_material(build_scene().export(file_type="glb"))
    return atomic_write(out, lambda fh: fh.write(data), binary=True)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else DEFAULT_OUT
    path = write_glb(out)
    mesh = _combined(build_parts())
    print(f"wrote {path}: {len(mesh.vertices)} vertices, {len(mesh.faces)} faces")
    print(f"bounds [m]: {np.round(mesh.bounds, 3).tolist()}")
    moments = np.round(mesh.principal_inertia_components, 4)
    print(f"mass (density 1) {mesh.mass:.4f}, principal moments {moments}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
