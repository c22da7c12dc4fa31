"""The built wheel works on its own: installed non-editable into a fresh virtual environment.

Oracle: the repository itself. The wheel is built from the files a commit would hold (tracked
plus untracked-but-not-ignored), installed with ``--no-deps`` into a new venv, and run from a
temporary directory in which the source tree is not importable. There the spacecraft mesh must
load byte for byte equal to ``assets/spacecraft.glb`` (not the fallback box), and
``attitude presets`` must list every ``propagation/scenarios/presets/*.toml``.

Fast and offline: the wheel is built without build isolation (setuptools >= 77 comes with the
``test`` extras; with an older one pip falls back to its isolated build, which needs the
network), and the fresh venv gets the third-party dependencies through a ``.pth`` line naming
this interpreter's site-packages, appended after its own, so that the installed
``attitude_lab`` comes from the wheel while numpy, scipy, trimesh, ... are not
downloaded again. A ``.pth`` line adds a directory without running the ``.pth`` files inside
it, so the editable finder of a development install is not activated.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from importlib import metadata
from pathlib import Path

import pytest
from test_repository import repo_files

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.timeout(300), pytest.mark.slow]  # builds and installs a wheel

#: Run inside the fresh venv: where the packages come from, and what the viewer loads.
PROBE = r"""
import json, logging, sys
logging.disable(logging.CRITICAL)
import attitude_lab, attitude_lab.cli, attitude_lab.propagation as propagation
import attitude_lab.viewer as viewer
from attitude_lab.viewer.scene import views as scene
model = scene.load_spacecraft_model()
print(json.dumps({
    "attitude_lab": attitude_lab.__file__,
    "cli": attitude_lab.cli.__file__,
    "propagation": propagation.__file__,
    "viewer": viewer.__file__,
    "resource": str(scene.mesh_resource()),
    "source": model.source,
    "glb": model.glb.hex(),
    "faces": int(len(model.mesh.faces)),
    "sys_path": sys.path,
}))
"""


def _version_tuple(text: str) -> tuple[int, ...]:
    parts = []
    for piece in text.split(".")[:2]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits or 0))
    return tuple(parts)


def _clean_env(extra_path: str | None = None) -> dict[str, str]:
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VIRTUAL_ENV")
    }
    env["PYTHONNOUSERSITE"] = "1"
    if extra_path:
        env["PATH"] = extra_path + os.pathsep + env.get("PATH", "")
    return env


def _run(cmd: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, (
        f"{' '.join(map(str, cmd))} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    )
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.fail("this test builds the wheel from a git checkout; git or .git is missing")
    base = tmp_path_factory.mktemp("wheel")
    src, dist, venv, work = base / "src", base / "dist", base / "venv", base / "work"
    for rel in repo_files():  # what a commit of the work tree would hold
        target = src / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, target)
    work.mkdir()
    env = _clean_env()

    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist)]
    try:
        if _version_tuple(metadata.version("setuptools")) >= (77,):
            build.append("--no-build-isolation")
    except metadata.PackageNotFoundError:
        pass
    _run([*build, str(src)], cwd=work, env=env)
    (wheel,) = dist.glob("attitude_lab-*.whl")

    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=work, env=env)
    vpy = venv / "bin" / "python"
    _run(
        [sys.executable, "-m", "pip", "--python", str(vpy), "install", "-q", "--no-deps"]
        + ["--no-index", str(wheel)],
        cwd=work,
        env=env,
    )
    site = Path(
        subprocess.run(
            [str(vpy), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
            env=env,
            cwd=work,
        ).stdout.strip()
    )
    ours = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "_attitude_test_deps.pth").write_text("\n".join(sorted(ours)) + "\n")
    return {"wheel": wheel, "venv": venv, "python": vpy, "work": work, "site": site}


def test_invariant_wheel_holds_the_mesh_and_presets_and_no_tests(installed):
    names = set(zipfile.ZipFile(installed["wheel"]).namelist())
    assert "attitude_lab/viewer/assets/spacecraft.glb" in names
    presets = sorted((ROOT / "propagation" / "scenarios" / "presets").glob("*.toml"))
    assert len(presets) >= 10
    for preset in presets:
        assert f"attitude_lab/propagation/scenarios/presets/{preset.name}" in names
    # One import namespace: nothing but attitude_lab (and the dist-info) at the top level, so
    # the wheel collides with no other distribution's names (PyPI has "attitude" and "sweeps").
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"attitude_lab"}, f"unexpected top-level entries: {sorted(tops)}"


#: Source folder of each installed package prefix (pyproject's package-dir).
_FOLDERS = {
    "attitude_lab/propagation/": "propagation/",
    "attitude_lab/sweeps/": "sweeps/",
    "attitude_lab/viewer/assets/": "assets/",
    "attitude_lab/viewer/": "viewer/",
    "attitude_lab/": "attitude_lab/",
}


def _source_of(wheel_name: str) -> str:
    for prefix, folder in _FOLDERS.items():
        if wheel_name.startswith(prefix):
            return folder + wheel_name[len(prefix) :]
    raise AssertionError(f"no source folder for {wheel_name}")


def test_invariant_wheel_holds_every_module_of_the_source_tree(installed):
    # A sub-package missing from pyproject's list would install silently without its modules.
    names = set(zipfile.ZipFile(installed["wheel"]).namelist())
    shipped = {_source_of(n) for n in names if n.endswith(".py")}
    expected = {
        str(p.relative_to(ROOT))
        for folder in ("propagation", "sweeps", "viewer", "assets", "attitude_lab")
        for p in (ROOT / folder).rglob("*.py")
        if "__pycache__" not in p.parts
    }
    assert expected - shipped == set(), f"not in the wheel: {sorted(expected - shipped)}"


def test_cross_installed_viewer_loads_the_committed_mesh_not_the_box(installed):
    env = _clean_env()
    out = _run([str(installed["python"]), "-c", PROBE], cwd=installed["work"], env=env)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    site = installed["site"].resolve()
    # The packages come from the wheel, never from the source tree.
    for key in ("attitude_lab", "cli", "propagation", "viewer", "resource"):
        assert Path(got[key]).resolve().is_relative_to(site), (key, got[key])
    assert not any(Path(p).resolve() == ROOT for p in got["sys_path"] if p)
    expected = (ROOT / "assets" / "spacecraft.glb").read_bytes()
    assert got["source"] != "box (fallback)"
    assert hashlib.sha256(bytes.fromhex(got["glb"])).digest() == hashlib.sha256(expected).digest()
    assert got["faces"] > 1000  # the fallback box has 12


def test_cross_installed_attitude_presets_lists_every_preset_file(installed):
    bindir = installed["venv"] / "bin"
    env = _clean_env(extra_path=str(bindir))
    out = _run([str(bindir / "attitude"), "presets"], cwd=installed["work"], env=env)
    expected = sorted(
        p.stem for p in (ROOT / "propagation" / "scenarios" / "presets").glob("*.toml")
    )
    assert len(expected) >= 10
    listed = out.stdout
    missing = [name for name in expected if name not in listed]
    assert not missing, f"attitude presets did not list {missing}:\n{listed}"


def _declared_setuptools_minimum() -> tuple[int, ...]:
    """The highest ``setuptools>=N`` of pyproject.toml (build system and test extras)."""
    import tomllib  # here: only this test reads the project file

    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    wanted = list(project["build-system"]["requires"])
    wanted += project["project"]["optional-dependencies"]["test"]
    minimums = [_version_tuple(r.split(">=", 1)[1]) for r in wanted if r.startswith("setuptools>=")]
    assert minimums, f"pyproject.toml declares no setuptools>=N: {wanted}"
    return max(minimums)


def test_cross_fresh_setup_venv_has_the_setuptools_pyproject_declares(tmp_path):
    """Oracle: pyproject.toml's own requirement, against the setuptools of a venv that
    ``scripts/setup.sh`` has just created (a fresh venv bundles an older one, 65.5 on 3.11)."""
    (tmp_path / "scripts").mkdir()
    shutil.copy2(ROOT / "scripts" / "setup.sh", tmp_path / "scripts" / "setup.sh")
    shutil.copy2(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    env = _clean_env()
    env["PYTHON"] = sys.executable
    _run(["bash", "scripts/setup.sh", "tools"], cwd=tmp_path, env=env)
    vpy = tmp_path / ".venv" / "bin" / "python"
    got = _run(
        [str(vpy), "-c", "from importlib import metadata; print(metadata.version('setuptools'))"],
        cwd=tmp_path,
        env=env,
    ).stdout.strip()
    assert _version_tuple(got) >= _declared_setuptools_minimum(), got
