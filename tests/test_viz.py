"""The meshcat viewer, in a real (headless) browser, and the wrench-space plots.

Every process a test starts (meshcat servers, Chromium) is stopped by it.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

from handplanner import Contacts, InputError, plan
from handplanner.cli import main
from handplanner.ows import ObjectWrenchSpace
from handplanner.world import translation

CHROMIUM = next((p for p in (os.environ.get("CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"),
                             shutil.which("chromium-browser"), shutil.which("google-chrome")) if p and os.path.exists(p)),
                None)
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="no Chromium binary (apt-get install chromium; .ci/run does)")


# ------------------------------------------------------------------ helpers
def screenshot(url: str, out: Path, tmp: Path, timeout: float = 120.0) -> np.ndarray:
    """Headless Chromium screenshot of url; returns (h, w, 3) floats in [0, 1]."""
    from matplotlib.image import imread

    profile = tmp / f"profile-{out.stem}"
    args = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
            "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
            "--disable-dev-shm-usage", f"--user-data-dir={profile}", f"--screenshot={out}", "--window-size=800,600",
            "--virtual-time-budget=10000", url]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        else:  # the browser's helpers share its session: make sure none outlives it
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    assert out.is_file(), f"Chromium wrote no screenshot (exit {proc.returncode}): {err.decode()[-2000:]}"
    return imread(str(out))[..., :3]


def _hex_hue(c: int) -> float:
    from matplotlib.colors import rgb_to_hsv

    return float(rgb_to_hsv(np.array([(c >> 16) & 255, (c >> 8) & 255, c & 255]) / 255.0)[0])


def count_hue(img: np.ndarray, color: int, width: float = 12.0 / 360.0) -> int:
    """Pixels of the colour's hue (any shading), saturated and not black."""
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(np.clip(img, 0, 1))
    dh = np.abs(hsv[..., 0] - _hex_hue(color))
    dh = np.minimum(dh, 1.0 - dh)
    return int(np.count_nonzero((dh < width) & (hsv[..., 1] > 0.3) & (hsv[..., 2] > 0.2)))


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def grasps(mug):
    # an evaluation budget, not a time budget: the same grasps on every machine
    # (the mug: the champagne glass's grasps within 400 candidates sat on its
    # rims, fragile contacts the planner now refuses)
    gs = plan(mug, "dlr_hand_ii", n=2, time_budget=120.0, seed=0, evaluations=150)
    assert gs, gs.message
    return gs


@pytest.fixture(scope="module")
def grasps_file(tmp_path_factory, mug, grasps):
    path = tmp_path_factory.mktemp("grasps") / "grasps.json"
    doc = {"object": {"name": mug.name, "path": None, "scale": 1.0}, "hand": "dlr_hand_ii", "seed": 0,
           "grasps": [g.to_dict() for g in grasps]}
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def viewer():
    from handplanner import viz

    v = viz.GraspViewer()
    proc = v.vis.window.server_proc
    yield v
    v.close()
    assert proc.poll() is not None, "the meshcat server outlived its viewer"


# ------------------------------------------------------------------ viewer
def test_close_stops_the_meshcat_server():
    from handplanner import viz

    v = viz.GraspViewer()
    proc = v.vis.window.server_proc
    assert proc.poll() is None
    v.close()
    assert proc.poll() is not None


def test_scene_tree_has_every_part(viewer, mug, grasps):
    from handplanner import viz

    viz.show(grasps, obj=mug, viewer=viewer)
    assert [r for r, _, _ in viewer.grasps] == list(range(len(grasps)))
    assert "mug" in viewer.title()


def test_the_world_is_drawn_where_it_is(viewer, mug, grasps):
    """The table's top face lies on the support plane (World.plane_in_object_frame),
    a box obstacle at its world pose, both in the object frame; show(world=)
    puts them in the scene."""
    from handplanner import World, viz

    world = World.on_table(mug, 0).add_box((0.05, 0.06, 0.07), translation(0.1, 0.0, 0.035), name="crate")
    parts = {name: (shape, T) for name, shape, T in viz.world_parts(world, 0.1)}
    assert set(parts) == {"table", "crate"}
    (shape, T), (n, d) = parts["table"], world.plane_in_object_frame()
    half = 0.5 * np.asarray(shape["size"])
    corners = np.array([[sx * half[0], sy * half[1], half[2], 1.0] for sx in (-1, 1) for sy in (-1, 1)]) @ T.T
    np.testing.assert_allclose(corners[:, :3] @ n, d, atol=1e-9)       # the top face on the plane
    np.testing.assert_allclose(T[:3, 2], n, atol=1e-9)
    below = T @ np.array([0.0, 0.0, -half[2], 1.0])
    assert below[:3] @ n < d                                             # the slab under it
    box_shape, T_box = parts["crate"]
    assert box_shape == {"kind": "box", "size": (0.05, 0.06, 0.07)}
    # the box's centre in the world, mapped back: where it was put
    centre_world = world.transform_object_to_world @ T_box[:, 3]
    np.testing.assert_allclose(centre_world[:3], [0.1, 0.0, 0.035], atol=1e-9)
    sent = []  # the paths meshcat is sent objects at (Path.lower() is its string)
    viewer.vis.window.send = lambda command: sent.append(command.path.lower() if hasattr(command, "path") else None)
    viz.show(grasps, obj=mug, viewer=viewer, world=world)
    assert "/meshcat/world/table" in sent and "/meshcat/world/crate" in sent


def test_cone_mesh_has_the_friction_half_angle():
    from handplanner.viz import cone_mesh

    n = np.array([0.0, 0.0, 1.0])
    v, f = cone_mesh(np.zeros(3), n, math.atan(0.5), 0.02)
    rim = v[1:-1]
    assert np.allclose(rim[:, 2], 0.02) and np.allclose(np.linalg.norm(rim[:, :2], axis=1), 0.01)
    assert f.max() == len(v) - 1


@needs_chromium
def test_live_viewer_draws_object_and_hand_in_chromium(viewer, mug, grasps, tmp_path):
    from handplanner import viz

    viewer.show_object(mug)  # an empty scene first: background, camera, no object
    viewer.vis["object"].delete()
    empty = screenshot(viewer.url(), tmp_path / "empty.png", tmp_path)
    viz.show(grasps, obj=mug, viewer=viewer)
    full = screenshot(viewer.url(), tmp_path / "full.png", tmp_path)
    for part in ("object", "hand"):
        c = viz.COLORS[part]
        assert count_hue(empty, c) < 20, part
        assert count_hue(full, c) > 500, (part, count_hue(full, c))
    # the contacts and their force arrows, with the hands and the object
    # hidden (the palm or the object may hide them from the camera)
    for r, _, _ in viewer.grasps:
        viewer.vis["grasps"][str(r)]["hand"].set_property("visible", False)
    viewer.vis["object"].set_property("visible", False)
    bare = screenshot(viewer.url(), tmp_path / "bare.png", tmp_path)
    assert count_hue(bare, viz.COLORS["contact"]) > 5
    assert count_hue(empty, viz.COLORS["force"]) < 5 and count_hue(bare, viz.COLORS["force"]) > 20


def test_force_arrows_end_at_their_contacts_along_the_forces(grasps):
    from handplanner.viz import force_arrows

    g = grasps[0]
    arrows = force_arrows(g.contacts.positions, g.contact_forces, 0.05)
    assert len(arrows) == len(g.contacts)  # every contact is loaded
    norms = np.linalg.norm(g.contact_forces, axis=1)
    for (start, vec), p, f, n in zip(arrows, g.contacts.positions, g.contact_forces, norms):
        np.testing.assert_allclose(start + vec, p, atol=1e-12)  # ends at the contact
        np.testing.assert_allclose(vec / np.linalg.norm(vec), f / n, atol=1e-12)  # the way the finger pushes
        assert np.linalg.norm(vec) == pytest.approx(0.05 * n / norms.max())


@needs_chromium
def test_static_html_opens_offline_in_chromium(grasps_file, tmp_path):
    from handplanner import viz

    out = tmp_path / "grasps.html"
    assert main(["show", str(grasps_file), "--html", str(out)]) == 0
    text = out.read_text()
    assert "mug" in text and "http://" not in text.split("<script>")[0]
    img = screenshot(out.as_uri(), tmp_path / "static.png", tmp_path)
    assert count_hue(img, viz.COLORS["object"]) > 500
    assert count_hue(img, viz.COLORS["hand"]) > 500


def test_show_html_writes_the_object_name_without_a_browser(grasps_file, tmp_path, capsys):
    out = tmp_path / "page.html"
    assert main(["show", str(grasps_file), "--html", str(out), "--rank", "1", "--no-animation"]) == 0
    assert "mug" in out.read_text()
    assert str(out) in capsys.readouterr().out


def test_show_bad_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["show", str(bad), "--html", str(tmp_path / "x.html")]) == 2
    assert "plan --out" in capsys.readouterr().err
    assert main(["show", str(tmp_path / "missing.json")]) == 2


# ------------------------------------------------------------------ plots
def _png_ok(path: Path) -> None:
    assert path.is_file() and path.stat().st_size > 5000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_ows_plot_command_writes_a_png(tmp_path, capsys):
    out = tmp_path / "ows.png"
    assert main(["ows", "cube", "--plot", str(out)]) == 0
    _png_ok(out)
    assert str(out) in capsys.readouterr().out


@pytest.mark.parametrize("plane", [(0, 1), (0, 4), (3, 4), (4, 5)])
def test_ellipsoid_projection_encloses_the_samples(glass, plane):
    from handplanner.plots import ellipse_projection

    ows = ObjectWrenchSpace.from_mesh(glass, mu=0.5, mass=glass.mass)
    c, M = ellipse_projection(ows, plane)
    x = ows.samples[:, list(plane)] - c
    assert np.all(np.einsum("ij,jk,ik->i", x, np.linalg.inv(M), x) <= 1 + 1e-9)
    # the projection is the shadow: its support function is the ellipsoid's in the plane
    t = np.linspace(0, 2 * np.pi, 50)
    U = np.zeros((50, 6))
    U[:, plane[0]], U[:, plane[1]] = np.cos(t), np.sin(t)
    u2 = U[:, list(plane)]
    h2 = u2 @ c + np.sqrt(np.einsum("ij,jk,ik->i", u2, M, u2))
    assert np.allclose(h2, ows.ellipsoid_support(U))


def test_ows_projections_png(glass, tmp_path):
    from handplanner import plots

    out = tmp_path / "proj.png"
    plots.ows_projections(ObjectWrenchSpace.from_mesh(glass, mu=0.5), out=out)
    _png_ok(out)


def test_slice_radii_of_an_antipodal_pair_are_analytic():
    """Two contacts at (+-R, 0, 0) pushing inward along x (friction mu,
    |f| <= 1): along +x one finger pushes with its whole unit force, r = 1;
    along +y both lean by atan(mu) (equal tangential forces, no torque),
    r = 2 mu / sqrt(1 + mu^2); the L1 model halves the latter."""
    from handplanner.plots import slice_radii

    R, mu = 0.03, 0.4
    c = Contacts([[R, 0, 0], [-R, 0, 0]], [[1, 0, 0], [-1, 0, 0]], mu)
    D = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    lean = mu / np.sqrt(1 + mu * mu)
    assert np.allclose(slice_radii(c, np.zeros(3), D, plane=(0, 1)), [1.0, 2 * lean, 1.0], atol=1e-6)
    assert np.allclose(slice_radii(c, np.zeros(3), D, plane=(0, 1), model="l1"), [1.0, lean, 1.0], atol=1e-6)
    # torque about the x axis (the line through both contacts): none at all
    assert slice_radii(c, np.zeros(3), np.array([[1.0, 0.0]]), plane=(3, 4))[0] < 1e-6
    with pytest.raises(InputError, match="model"):
        slice_radii(c, np.zeros(3), D, model="hull")


def test_gws_slice_holds_the_scaled_tws(mug, grasps, tmp_path):
    from handplanner import plots
    from handplanner.wrench import support

    ows = ObjectWrenchSpace.from_mesh(mug, mu=0.5, mass=mug.mass)
    c = grasps[0].contacts
    for plane in ((0, 1), (3, 4)):
        out = tmp_path / f"slice{plane[0]}{plane[1]}.png"
        fig = plots.gws_slice(c, ows, plane=plane, out=out, n=24)
        _png_ok(out)
        d = fig.slice_data
        assert d["k"] > 0
        assert np.all(d["tws_radius"] > 0) and np.all(d["tws_radius"] <= d["gws_radius"] * (1 + 1e-6))
        # slice boundary points lie on the GWS boundary: h(u) >= u.x for every direction, = for some
        pts = np.zeros((len(d["angles"]), 6))
        pts[:, plane[0]] = d["gws_radius"] * np.cos(d["angles"])
        pts[:, plane[1]] = d["gws_radius"] * np.sin(d["angles"])
        rng = np.random.default_rng(0)
        U = rng.normal(size=(3000, 6)) @ ows.inverse_map  # whitened random directions
        h, _ = support(c, U, ows.reference)
        assert np.all(pts @ U.T <= h[None, :] * (1 + 1e-6) + 1e-12)
