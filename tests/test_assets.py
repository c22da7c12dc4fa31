"""The spacecraft model ``assets/spacecraft.glb`` and its build script.

Oracles: closed-surface invariants and mass properties (the viewer's "inertia from mesh" uses
trimesh's), the body-axis layout documented in ``assets/build_spacecraft.py``, analytic box
inertia, regeneration (the committed file equals what the script builds now), and the viewer's
package-data lookup (it must read this very file).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import trimesh

ROOT = Path(__file__).resolve().parents[1]
GLB = ROOT / "assets" / "spacecraft.glb"


@pytest.fixture(scope="module")
def build():
    spec = importlib.util.spec_from_file_location(
        "build_spacecraft", ROOT / "assets" / "build_spacecraft.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def scene() -> trimesh.Scene:
    return trimesh.load(GLB, force="scene")


@pytest.fixture(scope="module")
def combined(scene) -> trimesh.Trimesh:
    return scene.to_mesh()


def test_invariant_committed_glb_has_the_documented_parts(build, scene):
    assert GLB.is_file()
    assert list(scene.geometry) == list(build.PART_NAMES)


def test_invariant_every_part_is_a_closed_positive_volume(scene):
    for name, mesh in scene.geometry.items():
        assert mesh.is_watertight, name
        assert mesh.is_winding_consistent, name
        assert mesh.volume > 0, name


def test_invariant_mass_properties_are_a_physical_body_about_the_origin(combined):
    assert combined.is_volume
    assert combined.mass > 0
    # The build shifts the model so its uniform-density centre of mass is the origin.
    np.testing.assert_allclose(combined.center_mass, 0.0, atol=1e-5)
    inertia = combined.moment_inertia
    np.testing.assert_allclose(inertia, inertia.T, atol=1e-12)
    moments = np.sort(np.linalg.eigvalsh(inertia))
    assert moments[0] > 0
    assert moments[0] + moments[1] >= moments[2]  # triangle inequality
    # Nearly principal in body axes: products of inertia below 1% of the smallest moment.
    off = inertia - np.diag(np.diag(inertia))
    assert np.abs(off).max() < 0.01 * moments[0]


def test_invariant_bounding_box_as_documented(build, combined):
    np.testing.assert_allclose(combined.bounds, build.documented_bounds(), atol=1e-5)
    # The rounded extents written in the script's docstring.
    doc = np.array([[-0.80, -3.40, -0.99], [0.60, 3.40, 1.27]])
    np.testing.assert_allclose(combined.bounds, doc, atol=0.005)


def test_invariant_parts_point_along_the_documented_body_axes(scene):
    geo = scene.geometry
    centre = {name: mesh.bounds.mean(axis=0) for name, mesh in geo.items()}
    extent = {name: np.ptp(mesh.bounds, axis=0) for name, mesh in geo.items()}
    for tag, sign in (("+y", 1.0), ("-y", -1.0)):
        panel = f"solar_panel_{tag}"
        assert sign * centre[panel][1] > 2.0  # out along body ±y
        np.testing.assert_allclose(extent[panel], [1.0, 2.4, 0.03], atol=1e-5)
        assert sign * centre[f"boom_{tag}"][1] > 0.5
    dish = geo["antenna_dish"]
    assert centre["antenna_dish"][2] > 0.7  # above the +z face
    np.testing.assert_allclose(centre["antenna_dish"][:2], 0.0, atol=0.01)  # on the z axis
    # Boresight +z: the rim is higher than the vertex.
    rim = dish.vertices[np.hypot(dish.vertices[:, 0], dish.vertices[:, 1]) > 0.44]
    assert rim[:, 2].min() > dish.vertices[:, 2].min() + 0.1
    assert centre["thruster_nozzle"][2] < -0.7
    assert centre["star_tracker"][0] < -0.6


def test_cross_bus_inertia_matches_the_analytic_box(scene):
    bus = scene.geometry["bus"]
    a, b, c = np.ptp(bus.bounds, axis=0)
    np.testing.assert_allclose([a, b, c], [1.2, 1.0, 1.4], atol=1e-6)
    m = bus.mass
    analytic = m / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(np.diag(bus.moment_inertia), analytic, rtol=1e-5)


def test_invariant_parts_carry_uniform_vertex_colours(build, scene):
    colours = {}
    for name, mesh in scene.geometry.items():
        # With a material trimesh keeps the COLOR_0 attribute beside it.
        vc = np.asarray(mesh.visual.vertex_attributes["color"])
        assert vc.shape == (len(mesh.vertices), 4), name
        assert (vc == vc[0]).all(), name
        colours[name] = tuple(vc[0])
    assert colours["bus"] == build.GOLD
    assert colours["solar_panel_+y"] == build.PANEL_BLUE
    assert colours["antenna_dish"] == build.WHITE


def test_published_parts_are_matte_not_the_gltf_default_metal():
    """glTF 2.0 sec. 3.9.2: a primitive without a material is metallic 1, roughness 1; with the
    viewer's lighting (no environment map) metal shows only reflected highlights, so every
    part must name a non-metallic material."""
    import json
    import struct

    glb = GLB.read_bytes()
    (json_len,) = struct.unpack_from("<I", glb, 12)
    doc = json.loads(glb[20 : 20 + json_len])
    for mesh in doc["meshes"]:
        for primitive in mesh["primitives"]:
            pbr = doc["materials"][primitive["material"]]["pbrMetallicRoughness"]
            assert pbr["metallicFactor"] == 0.0, mesh["name"]
            assert pbr["roughnessFactor"] >= 0.5, mesh["name"]
            assert "COLOR_0" in primitive["attributes"], mesh["name"]


def test_invariant_regenerating_reproduces_the_committed_geometry(build, scene, tmp_path):
    parts = build.build_parts()
    assert list(parts) == list(scene.geometry)
    for name, mesh in parts.items():
        committed = scene.geometry[name]
        # GLB stores float32 positions: the rebuilt float64 vertices rounded to float32 are equal.
        np.testing.assert_array_equal(
            committed.vertices, mesh.vertices.astype(np.float32).astype(np.float64), err_msg=name
        )
        np.testing.assert_array_equal(committed.faces, mesh.faces, err_msg=name)
    out = build.write_glb(tmp_path / "rebuilt.glb")
    rebuilt = trimesh.load(out, force="scene")
    for name, mesh in rebuilt.geometry.items():
        np.testing.assert_array_equal(mesh.vertices, scene.geometry[name].vertices, err_msg=name)


def test_cross_viewer_finds_the_committed_glb_as_package_data(combined):
    # The viewer reads the mesh with importlib.resources from ``viewer.assets`` (the top-level
    # assets/ folder, mapped in pyproject.toml): it must be this very file, not the fallback box.
    # tests/test_wheel_install.py checks the same from a non-editable install.
    from attitude_lab.viewer.scene.views import (
        FALLBACK_SOURCE,
        load_spacecraft_model,
        mesh_resource,
    )

    assert mesh_resource().read_bytes() == GLB.read_bytes()
    model = load_spacecraft_model()
    assert model.source != FALLBACK_SOURCE
    assert model.glb == GLB.read_bytes()
    np.testing.assert_allclose(model.mesh.volume, combined.volume, rtol=1e-9)
    assert len(model.mesh.faces) == len(combined.faces)


def test_invariant_unreadable_mesh_falls_back_to_a_box_with_a_warning(tmp_path, caplog):
    from attitude_lab.viewer.scene.views import FALLBACK_SOURCE, load_spacecraft_model

    missing = tmp_path / "missing.glb"
    with caplog.at_level("WARNING"):
        model = load_spacecraft_model(missing)
    assert model.source == FALLBACK_SOURCE and len(model.mesh.faces) == 12
    assert str(missing) in caplog.text
