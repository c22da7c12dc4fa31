"""Independent oracles shared by several test files (never computed by the code under test).

* :data:`SEED_INERTIA`, :data:`SEED_OMEGA0`, :data:`SEED_Q0`: the seed body, Vincenzi's
  torque-free validation case (Vincenzi sec. 3), the one copy every test file and benchmark
  imports. ``SEED_Q0`` is Vincenzi's q_inertia->body as printed (8 digits: normalise it);
  Vincenzi prints no inertia or rates, so ``SEED_INERTIA`` and ``SEED_OMEGA0`` are the
  project's values for his description (dominant y spin), as the ``seed_torque_free`` preset
  says. Typed in here independently of the preset's copy; tests/test_scenarios.py checks the
  preset against them.
* :data:`PATERA_TABLE1`, :data:`PATERA_TABLE2`: Patera's Tables 1 and 2 (Sections 6
  and 7), typed in here from the paper, independently of ``propagation.scenarios.rate_profiles``'
  copy.
* :func:`patera_table2_rhs`: ``q_dot`` of Table 2's rate history written out in scalars.
* :func:`dop853_reference`: scipy's DOP853 at tight tolerances on a given 7-state
  right-hand side (the integrator is scipy's, not the project's).
* :func:`classical_axisymmetric`: the textbook torque-free motion of an axisymmetric body,
  written from its derivation with the quaternion algebra (itself checked against scipy in
  tests/test_quaternion.py) and checked against DOP853 in tests/test_slewing.py.
"""

from __future__ import annotations

import html
import math
import re
from html.parser import HTMLParser

import numpy as np
from attitude_lab.propagation.core.quaternion import (
    quat_from_axis_angle,
    quat_multiply,
    quat_normalize,
    quat_rotate,
)
from markdown_it import MarkdownIt
from scipy.integrate import solve_ivp

#: The seed body (Vincenzi sec. 3): inertia [kg m^2], body rates [rad/s], q_BN [x, y, z, w]
#: as printed.
SEED_INERTIA = np.array([[1200.0, -25.0, -40.0], [-25.0, 1500.0, 30.0], [-40.0, 30.0, 900.0]])
SEED_OMEGA0 = np.array([0.02, 0.35, -0.03])
SEED_Q0 = np.array([-0.02085965, -0.75043611, 0.32660553, 0.57422935])
for _arr in (SEED_INERTIA, SEED_OMEGA0, SEED_Q0):
    _arr.setflags(write=False)  # shared by several test files: none may change them

#: Table 1 (Section 6): case -> (time s, Theta deg, w0 rad/s, w1 rad/s^2).
PATERA_TABLE1 = {
    1: (100, 60, 300, 0),
    2: (100, 60, 300, 1),
    3: (80, 50, 200, 1),
    4: (60, 30, 400, 2),
    5: (40, 20, 500, 3),
}
#: Table 2 (Section 7, 40 s each): case -> (theta deg, w0, w1, w2, w3, I_T, I_S).
PATERA_TABLE2 = {
    1: (30, 60, 0, 0, 25, 10, 15),
    2: (30, 60, 0, 0, 25, 10, 5),
    3: (60, 45, 2, 1, 25, 20, 10),
    4: (75, 75, 2, 2, 80, 10, 30),
    5: (50, 25, 4, 0.5, 60, 30, 10),
}


def dop853_reference(t, q0, omega0, fun, *, args=(), dense=False):
    """scipy's DOP853 at rtol 1e-13, atol 1e-15 on the 7-state ``[q, omega]`` with the
    right-hand side ``fun(t, y, *args)``: ``(q (N, 4) normalised, omega (N, 3), solution)``
    at the times ``t``; ``RuntimeError`` with scipy's message when it fails."""
    sol = solve_ivp(
        fun,
        (t[0], t[-1]),
        np.concatenate([q0, omega0]),
        method="DOP853",
        rtol=1e-13,
        atol=1e-15,
        t_eval=t,
        args=args,
        dense_output=dense,
    )
    if not sol.success:
        raise RuntimeError(sol.message)
    return quat_normalize(sol.y[:4].T), sol.y[4:].T, sol


def patera_table2_rhs(theta, w, i_t, i_s):
    """``q_dot = 1/2 q ⊗ omega`` for Table 2's rates (Patera eqs. 27, 30, 79-80) written out in
    scalars from the paper, fast enough for DOP853 at rtol 1e-13: ``theta`` [rad], ``w`` the
    four coefficients of ``omega(t) = w0 + w1 t + w2 sin(w3 t)``, ``i_t``/``i_s`` [kg m^2]."""
    w0, w1, w2, w3 = w
    kappa = math.cos(theta) * (i_s / i_t - 1.0)
    st, ct = math.sin(theta), math.cos(theta)

    def rhs(t, q):
        m = w0 + w1 * t + w2 * math.sin(w3 * t)
        lam = w0 * t + 0.5 * w1 * t * t + (w2 / w3) * (1.0 - math.cos(w3 * t))
        p = kappa * lam
        wx, wy, wz = m * st * math.cos(p), m * st * math.sin(p), m * ct
        x, y, z, s = q
        return [
            0.5 * (s * wx + y * wz - z * wy),
            0.5 * (s * wy + z * wx - x * wz),
            0.5 * (s * wz + x * wy - y * wx),
            -0.5 * (x * wx + y * wy + z * wz),
        ]

    return rhs


def classical_axisymmetric(inertia, omega0, q0, t):
    """The textbook torque-free axisymmetric solution, independent of the slewing code.

    Derivation: with symmetry axis ``k`` (unique moment ``I_S``, the other two ``I_T``) and
    ``h_B = I omega``, let the body precess about the inertially fixed ``h_N = R(q0) h_B0`` at
    ``w_p = |h| / I_T`` and spin relative to that about its own ``k`` at
    ``sigma = (I_T - I_S) / I_T * omega_3`` (``omega_3 = omega · k``):
    ``q(t) = quat(h_N, w_p t) ⊗ q0 ⊗ quat(k, sigma t)``. Its body rate is
    ``w_p R(q)^T h_N/|h| + sigma k = R(k, sigma t)^T (h_B0 / I_T + sigma k)``, and
    ``h_B0 / I_T + sigma k`` has the transverse part of ``omega0`` and axial part
    ``(I_S + I_T - I_S) omega_3 / I_T = omega_3``: it is ``omega0``. So
    ``omega_B(t) = R(k, -sigma t) omega0``, which solves Euler's equations (the transverse rate
    turns about ``k`` at ``(I_S - I_T)/I_T omega_3``). Returns ``(q (N, 4), omega (N, 3))``.
    """
    moments, axes = np.linalg.eigh(inertia)
    if abs(moments[1] - moments[0]) < abs(moments[2] - moments[1]):
        i_t, i_s, k = moments[0], moments[2], axes[:, 2]
    else:
        i_t, i_s, k = moments[2], moments[0], axes[:, 0]
    h_b = inertia @ omega0
    h = np.linalg.norm(h_b)
    h_n = quat_rotate(q0, h_b)
    sigma = (i_t - i_s) / i_t * float(omega0 @ k)
    prec = quat_from_axis_angle(h_n, h / i_t * t)
    spin = quat_from_axis_angle(k, sigma * t)
    q = quat_multiply(quat_multiply(prec, q0), spin)
    omega = quat_rotate(quat_from_axis_angle(k, -sigma * t), omega0)
    return q, omega


# ---- cross-site scripting: published payloads and a CommonMark parser as the judge ------------

#: Payloads from the OWASP XSS Filter Evasion Cheat Sheet and the issue's report (issue 19,
#: item 3), plus markdown's own ways to carry a URL, an image (viser's server reads a markdown
#: image's path from its own disk) or to break a table.
XSS_PAYLOADS: tuple[str, ...] = (
    "<script>window.__xss=1</script>",
    '<img src=x onerror="window.__xss=1">',
    '<iframe srcdoc="<script>parent.__xss=1</script>"></iframe>',
    "<svg onload=window.__xss=1>",
    '<a href="javascript:window.__xss=1">click</a>',
    "<IMG SRC=JaVaScRiPt:alert('XSS')>",
    "<<SCRIPT>window.__xss=1//<</SCRIPT>",
    '<body onload="window.__xss=1">',
    "<!-- a comment --><style>*{display:none}</style>",
    "[click](javascript:window.__xss=1)",
    "[click](data:text/html;base64,PHNjcmlwdD53aW5kb3cuX194c3M9MTwvc2NyaXB0Pg==)",
    "![x](/etc/hostname.png)",
    "<javascript:alert(1)>",
    "[ref]: javascript:alert(1)",
    "&lt;script&gt;window.__xss=1&lt;/script&gt;",
    "&#60;img src=x onerror=alert(1)&#62;",
    "a | b | c",
    "**bold** _em_ `code` # not a heading",
)

#: Elements a safe markdown text may render to (CommonMark and GFM tables/strikethrough),
#: and the one attribute they may carry (a table cell's alignment).
SAFE_MARKDOWN_TAGS = frozenset(
    "p strong em code pre ul ol li h1 h2 h3 h4 h5 h6 blockquote hr br table thead tbody tr th "
    "td s del".split()
)


def markdown_problems(markdown: str) -> list[str]:
    """What in ``markdown`` a CommonMark renderer would turn into HTML, a link or an image.

    The judge is markdown-it-py (a CommonMark implementation independent of the app, with raw
    HTML on as in viser's client, GFM tables and strikethrough): no ``html_block`` or
    ``html_inline`` token, no link, image or autolink, and every rendered element in
    :data:`SAFE_MARKDOWN_TAGS` with no attribute but a cell's ``style`` and a code block's
    ``language-`` class. Also viser's own
    server-side image pattern (viser 1.1.1 ``_gui_handles._parse_markdown``: it reads the
    image's path from the server's disk) must not match.
    """
    parser = MarkdownIt("commonmark", {"html": True}).enable(["table", "strikethrough"])
    problems: list[str] = []
    stack = list(parser.parse(markdown))
    while stack:
        tok = stack.pop()
        if tok.type in ("html_block", "html_inline", "link_open", "image"):
            problems.append(f"{tok.type}: {tok.content or tok.attrs!r}")
        stack.extend(tok.children or ())

    class Tags(HTMLParser):
        def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
            allowed = [
                (k == "style" and tag in ("td", "th"))
                or (k == "class" and tag == "code" and str(v).startswith("language-"))
                for k, v in attrs
            ]
            if tag not in SAFE_MARKDOWN_TAGS or not all(allowed):
                problems.append(f"element <{tag} {attrs}>")

    Tags().feed(parser.render(markdown))
    if re.search(r"\!\[([^]]*)\]\(([^]]*)\)", markdown):
        problems.append("viser's server would read a markdown image from its disk")
    return problems


def markdown_shown_text(markdown: str) -> str:
    """The text a one-line markdown ``markdown`` shows (markdown-it-py's rendering, tags
    removed, entities decoded)."""
    rendered = MarkdownIt("commonmark", {"html": True}).renderInline(markdown)
    return html.unescape(re.sub(r"<[^>]*>", "", rendered))
