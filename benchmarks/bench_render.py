"""Frame cost of the app's headless render against a raw WebGL2 page of the same triangles.

Run: ``.venv/bin/python benchmarks/bench_render.py [--frames N] [--sizes 320x180 1280x720]``
(minutes: every frame is software-rendered).

Issue 21 asks for the app's per-frame cost within 2x of what the same Chromium can do with the
same geometry and canvas size. For each view (momentum, spacecraft) and size it prints:

* the app: the median of ``--frames`` renders (``ClientHandle.get_render`` through the app's
  guard, JPEG transport, the way ``attitude video`` asks) of ``seed_torque_free`` at t = 100 s,
  after one warm-up render; and the warm-up render itself (the first frame: shader compilation);
* the raw page: one ``<canvas>`` (WebGL2, 4x MSAA), no viser and no three.js, drawing the same
  triangles the view draws: for the momentum view the ellipsoid and the sphere of
  ``viewer.compute.geometry.prepare_geometry`` (translucent, double-sided, in the app's draw
  order), for the spacecraft view the mesh of ``assets/spacecraft.glb`` with its vertex colours
  (opaque), Lambert-shaded (one directional light and an ambient term), seen from the app's own
  camera (``viewer.scene.views.frame_view``); each frame drawn and read back with
  ``readPixels`` (so it is finished), the median of ``--frames``;
* their ratio (app / raw) and the load average. The lines, axes and labels of the app's view
  are not in the raw page: the ratio charges them to the app.
"""

from __future__ import annotations

import io
import statistics
import time
from typing import Any

import numpy as np
from _common import print_load, repeat_parser  # the checkout first on sys.path
from attitude_lab.propagation.scenarios.scenario import load_scenario, propagate_scenario
from attitude_lab.viewer.compute.geometry import prepare_geometry
from attitude_lab.viewer.offline.browser import launch_browser, start_playwright
from attitude_lab.viewer.offline.screenshot import _silenced, rendering_session
from attitude_lab.viewer.scene.views import BLUE, GREEN, frame_view, load_spacecraft_model
from attitude_lab.viewer.server.security import render

TIME_S = 100.0
VIEWS = ("momentum", "spacecraft")

RAW_PAGE = """
<html><body style="margin:0;background:#fff"><canvas id="c"></canvas><script>
window.setup = (w, h, meshes, mvp) => {
  const c = document.getElementById("c");
  c.width = w; c.height = h; c.style.width = w + "px"; c.style.height = h + "px";
  const gl = c.getContext("webgl2", {antialias: true, preserveDrawingBuffer: true});
  const vs = `#version 300 es
    in vec3 p; in vec3 n; in vec4 col; uniform mat4 mvp; out vec3 vn; out vec4 vc;
    void main() { gl_Position = mvp * vec4(p, 1.0); vn = n; vc = col; }`;
  const fs = `#version 300 es
    precision mediump float; in vec3 vn; in vec4 vc; out vec4 o;
    void main() {
      vec3 nn = normalize(gl_FrontFacing ? vn : -vn);
      float d = max(dot(nn, normalize(vec3(-0.2, -0.2, 1.0))), 0.0);
      o = vec4(vc.rgb * (0.35 + 0.75 * d), vc.a);
    }`;
  const prog = gl.createProgram();
  for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
    const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
    gl.attachShader(prog, s);
  }
  gl.bindAttribLocation(prog, 0, "p"); gl.bindAttribLocation(prog, 1, "n");
  gl.bindAttribLocation(prog, 2, "col");
  gl.linkProgram(prog); gl.useProgram(prog);
  gl.uniformMatrix4fv(gl.getUniformLocation(prog, "mvp"), false, new Float32Array(mvp));
  const objs = meshes.map((m) => {
    const vao = gl.createVertexArray(); gl.bindVertexArray(vao);
    [[0, m.p, 3], [1, m.n, 3], [2, m.c, 4]].forEach(([loc, data, k]) => {
      const b = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, b);
      gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(data), gl.STATIC_DRAW);
      gl.enableVertexAttribArray(loc); gl.vertexAttribPointer(loc, k, gl.FLOAT, false, 0, 0);
    });
    return {vao, count: m.p.length / 3, translucent: m.translucent};
  });
  const pixels = new Uint8Array(w * h * 4);
  gl.enable(gl.DEPTH_TEST);
  window.frame = () => {
    gl.clearColor(1, 1, 1, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    for (const o of objs) {
      gl.bindVertexArray(o.vao);
      if (o.translucent) {  // as three.js draws a double-sided transparent mesh: back, front
        gl.enable(gl.BLEND);
        gl.blendFuncSeparate(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA, gl.ONE, gl.ONE_MINUS_SRC_ALPHA);
        gl.enable(gl.CULL_FACE);
        gl.cullFace(gl.FRONT); gl.drawArrays(gl.TRIANGLES, 0, o.count);
        gl.cullFace(gl.BACK); gl.drawArrays(gl.TRIANGLES, 0, o.count);
      } else {
        gl.disable(gl.BLEND); gl.enable(gl.CULL_FACE); gl.cullFace(gl.BACK);
        gl.drawArrays(gl.TRIANGLES, 0, o.count);
      }
    }
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
  };
};
window.timeFrames = (n) => {
  const t = [];
  for (let i = 0; i < n; i++) { const s = performance.now(); window.frame();
    t.push(performance.now() - s); }
  return t;
};
</script></body></html>
"""


def _flat(verts: np.ndarray, faces: np.ndarray, rgba: np.ndarray, translucent: bool) -> dict:
    """Unindexed triangles with flat normals (what the page draws), as JSON-able lists."""
    tri = np.asarray(verts, np.float64)[np.asarray(faces, np.int64)]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    colours = np.broadcast_to(np.asarray(rgba, np.float64), (len(faces) * 3, 4))
    return {
        "p": tri.reshape(-1).tolist(),
        "n": np.repeat(normal, 3, axis=0).reshape(-1).tolist(),
        "c": np.asarray(colours).reshape(-1).tolist(),
        "translucent": translucent,
    }


def _view_projection(view: str, width: int, height: int, centre_key: str) -> tuple[Any, Any]:
    """Column-major view-projection matrix of the app's camera for ``view``, and the object's
    origin in the world (the app's ``/mom`` or ``/sc`` position)."""
    f = frame_view(view, aspect=width / height, fov_deg=75.0)
    eye, target, up = f.position, f.look_at, np.array([0.0, 0.0, 1.0])
    fwd = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, fwd)
    look = np.eye(4)
    look[0, :3], look[1, :3], look[2, :3] = right, true_up, -fwd
    look[:3, 3] = -look[:3, :3] @ eye
    near, far, t = 0.05, 500.0, np.tan(np.radians(75.0) / 2.0)
    proj = np.zeros((4, 4))
    proj[0, 0], proj[1, 1] = 1.0 / (t * width / height), 1.0 / t
    proj[2, 2], proj[2, 3] = -(far + near) / (far - near), -2.0 * far * near / (far - near)
    proj[3, 2] = -1.0
    origin = f.mom_center if centre_key == "mom" else f.sc_center
    model = np.eye(4)
    model[:3, 3] = origin
    return (proj @ look @ model).T.reshape(-1).tolist(), origin


def _raw_meshes(view: str, geometry: Any, parts: Any) -> list[dict]:
    if view == "momentum":
        parts = [
            (geometry.ellipsoid, (*np.array(GREEN) / 255.0, 0.38)),
            (geometry.sphere, (*np.array(BLUE) / 255.0, 0.3)),
        ]
        if geometry.sphere_first:
            parts.reverse()
        return [_flat(v, f, rgba, True) for (v, f), rgba in parts]
    meshes = []
    for geom in parts.geometry.values():
        attrs = getattr(geom.visual, "vertex_attributes", {})
        colour = np.asarray(attrs["color"] if "color" in attrs else geom.visual.vertex_colors)
        meshes.append(_flat(geom.vertices, geom.faces, colour[0] / 255.0, False))
    return meshes


def _raw_frame_ms(browser: Any, width: int, height: int, meshes: list, mvp: list, n: int) -> float:
    page = browser.new_page(viewport={"width": width, "height": height})
    try:
        page.set_content(RAW_PAGE)
        page.evaluate(
            "([w, h, m, mvp]) => window.setup(w, h, m, mvp)", [width, height, meshes, mvp]
        )
        page.evaluate("() => window.timeFrames(2)")  # compile and warm up
        times = page.evaluate(f"() => window.timeFrames({int(n)})")
        return float(statistics.median(times))
    finally:
        page.close()


def _app_frame_s(view: str, width: int, height: int, n: int) -> tuple[float, float]:
    scenario = load_scenario("seed_torque_free")
    deadline = time.monotonic() + 1800.0
    with (
        _silenced(),
        rendering_session(
            scenario, width=width, height=height, view=view, deadline=deadline
        ) as renderer,
    ):
        session = renderer._session  # noqa: SLF001 - the benchmark times get_render itself
        session.set_time(TIME_S)
        start = time.perf_counter()
        render(session.client, height=height, width=width, timeout=600.0)
        first = time.perf_counter() - start
        times = []
        for _ in range(n):
            start = time.perf_counter()
            render(session.client, height=height, width=width, timeout=600.0)
            times.append(time.perf_counter() - start)
    return first, float(statistics.median(times))


def main() -> None:
    parser = repeat_parser(__doc__, default=3)
    parser.add_argument("--frames", type=int, default=5, help="frames timed per figure")
    parser.add_argument("--sizes", nargs="+", default=["320x180", "1280x720"])
    args = parser.parse_args()
    print_load()
    sizes = [tuple(int(x) for x in s.lower().split("x")) for s in args.sizes]
    import trimesh  # the mesh's parts with their colours (the raw page draws each)

    parts = trimesh.load(io.BytesIO(load_spacecraft_model().glb), file_type="glb")
    geometry = prepare_geometry(propagate_scenario(load_scenario("seed_torque_free")))
    # The raw pages first, in their own Playwright (one sync Playwright per thread at a time).
    raw: dict[tuple[str, int, int], tuple[float, int]] = {}
    playwright = start_playwright()
    browser = launch_browser(playwright)
    try:
        for view in VIEWS:
            meshes = _raw_meshes(view, geometry, parts)
            triangles = sum(len(m["p"]) // 9 for m in meshes)
            for width, height in sizes:
                key = "mom" if view == "momentum" else "sc"
                mvp, _origin = _view_projection(view, width, height, key)
                ms = _raw_frame_ms(browser, width, height, meshes, mvp, args.frames)
                raw[view, width, height] = ms, triangles
    finally:
        browser.close()
        playwright.stop()
    print(
        f"{'view':11s} {'size':>9s} {'app first s':>11s} {'app ms':>9s} {'raw ms':>8s} "
        f"{'app/raw':>8s} {'triangles':>9s}"
    )
    for view in VIEWS:
        for width, height in sizes:
            raw_ms, triangles = raw[view, width, height]
            first, app_s = _app_frame_s(view, width, height, args.frames)
            print(
                f"{view:11s} {f'{width}x{height}':>9s} {first:11.2f} {app_s * 1e3:9.0f} "
                f"{raw_ms:8.1f} {app_s * 1e3 / raw_ms:8.1f} {triangles:9d}",
                flush=True,
            )
    print_load("at end")


if __name__ == "__main__":
    main()
