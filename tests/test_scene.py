"""Scenes: meshes, cameras, ray casting, and the reflection sum with visibility (issue 15).

Oracles: closed forms (a cube's angle-weighted corner normals, a sphere's shadow on a plane,
the sphere scene's old cameras), a brute-force twin of the visible sum (every cell's shadow ray
cast one by one and summed with ``evaluate_brdf``), and the unshadowed reference where nothing
can occlude. The shared meshes are read from ``../shared/data/meshes``; tests that need them skip
when the folder is absent.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from conftest import REPO_ROOT
from domega.brdf import parse_brdf
from domega.environment import EnvironmentMap, read
from domega.environment.procedural import sky
from domega.errors import DomegaError, DomegaWarning
from domega.estimator.reference import evaluate_brdf, reference
from domega.estimator.visibility import cell_groups, estimate_visible, light_groups, visible_reference
from domega.scene import Camera, Ground, Scene, Tracer, load_mesh, mesh_from_arrays
from domega.shading import shading_points
from domega.shading.scene import default_camera, scene_points
from domega.sphere import LatLong

MESH_DIR = REPO_ROOT.parent / "shared" / "data" / "meshes"
#: the visible sum and its twin add the same terms in another order: float64 rounding
TWIN_RTOL = 1e-10


def shared_mesh(name: str):
    path = MESH_DIR / f"{name}.obj"
    if not path.exists():
        pytest.skip(f"shared mesh {path} is absent")
    return load_mesh(path)


def cube() -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = []
    for a, b, c, d in quads:
        f += [(a, b, c), (a, c, d)]
    f = np.array(f)
    # Orient every face outward.
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    inward = np.einsum("fc,fc->f", n, v[f].mean(axis=1)) < 0
    f[inward] = f[inward][:, ::-1]
    return v, f


def constant_map(value: float = 1.0, width: int = 256) -> EnvironmentMap:
    part = LatLong(width, width // 2)
    return EnvironmentMap(part, np.full((part.size, 3), value))


# ---- meshes ------------------------------------------------------------------------------------

def test_shared_meshes_load_with_their_readme_counts():
    spot, bunny = shared_mesh("spot"), shared_mesh("bunny")
    assert (len(spot.vertices), spot.triangle_count) == (2930, 5856)  # the OBJ's corners merged
    assert (len(bunny.vertices), bunny.triangle_count) == (503, 1002)
    assert spot.degenerate_normals == 0 and not spot.normals_from_file
    lo, hi = spot.bounds  # world coordinates as in the file: nothing re-centred
    assert np.allclose(lo, [-0.4716, -0.7368, -0.6689], atol=1e-3) and np.allclose(hi, [0.4716, 0.9536, 1.049], atol=1e-3)


def test_angle_weighted_normals_of_a_cube_are_its_diagonals():
    # Each corner sees three faces at a right angle each (one or two triangles per face): angle
    # weighting gives exactly the diagonal; area weighting would tilt it toward the two-triangle faces.
    v, f = cube()
    m = mesh_from_arrays(v, f)
    assert np.allclose(m.vertex_normals, v / np.sqrt(3.0), atol=1e-12)


def test_degenerate_normals_are_counted_and_replaced():
    # Two faces on the same three vertices, opposite orientations: their normals cancel.
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]])
    f = np.array([[0, 1, 2], [0, 2, 1], [1, 2, 3]])
    m = mesh_from_arrays(v, f)
    assert m.degenerate_normals >= 1
    assert np.allclose(np.linalg.norm(m.vertex_normals, axis=1), 1.0)


@pytest.mark.parametrize("text, what", [
    ("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "NaN"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
])
def test_bad_mesh_files_are_errors_naming_the_file(tmp_path, text, what):
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(DomegaError, match=f"bad.obj.*{what}"):
        load_mesh(path)


def test_unreadable_and_missing_meshes(tmp_path):
    with pytest.raises(DomegaError, match="no such file"):
        load_mesh(tmp_path / "none.obj")
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises(DomegaError, match="junk.ply"):
        load_mesh(junk)
    with pytest.raises(DomegaError, match="unknown mesh format"):
        load_mesh(junk.rename(tmp_path / "junk.xyz"))


def test_glb_and_ply_round_trip(tmp_path):
    import trimesh

    v, f = cube()
    t = trimesh.Trimesh(v, f, process=False)
    for suffix in (".ply", ".glb"):
        t.export(tmp_path / f"c{suffix}")
        m = load_mesh(tmp_path / f"c{suffix}")
        assert m.triangle_count == 12 and np.allclose(np.sort(m.vertices, axis=0), np.sort(v, axis=0))


# ---- cameras -----------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["ortho", "persp"])
def test_sphere_scene_keeps_the_old_framings(kind):
    old = shading_points(kind, 48)
    cam = default_camera(Scene(), kind)
    o, d, pix = cam.rays(48, 48)
    hits = Tracer(None).intersect(o, d)
    assert np.array_equal(pix[hits.ray], old.pixels)
    assert np.allclose(hits.normals, old.normals, atol=1e-12)


def test_fov_is_horizontal():
    cam = Camera("persp", (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), fov_deg=60.0)
    o, d, _ = cam.rays(200, 100)
    # The left edge of the first pixel column is at 30 degrees; its centre half a pixel in.
    half = np.tan(np.deg2rad(30.0))
    x_centre = (2 * 0.5 / 200 - 1.0) * half
    assert np.isclose(d[0, 0] / -d[0, 2], x_centre, rtol=1e-12)
    assert np.isclose(d[0, 1] / -d[0, 2], (1.0 - 1.0 / 100) * 0.5 * half, rtol=1e-12)


@pytest.mark.parametrize("kw, match", [
    (dict(look_from=(0, 0, 0), look_at=(0, 0, 0)), "same point"),
    (dict(look_from=(0, 0, 0), look_at=(0, 1, 0)), "parallel"),
    (dict(look_from=(0, 0, 0), look_at=(0, 0, 1), fov_deg=180.0), "--fov"),
])
def test_bad_cameras(kw, match):
    with pytest.raises(DomegaError, match=match):
        Camera("persp", **kw)


def test_default_framing_holds_the_mesh():
    spot = shared_mesh("spot")
    sp = scene_points(Scene(spot), 48, "persp")
    m = sp.mask > 0
    assert m.any() and not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())


# ---- ray casting -------------------------------------------------------------------------------

def test_embree_hits_on_a_fine_icosphere_match_the_sphere():
    import trimesh

    ico = trimesh.creation.icosphere(5)
    tracer = Tracer(mesh_from_arrays(ico.vertices, ico.faces))
    cam = default_camera(Scene(), "persp")
    o, d, _ = cam.rays(32, 32)
    a, b = tracer.intersect(o, d), Tracer(None).intersect(o, d)
    same = np.intersect1d(a.ray, b.ray)
    assert len(same) > 0.95 * len(b.ray)
    ia, ib = np.searchsorted(a.ray, same), np.searchsorted(b.ray, same)
    # An icosphere of 20480 faces deviates from the sphere by ~1.2e-4 radius (chord sagitta).
    assert np.abs(a.positions[ia] - b.positions[ib]).max() < 2e-3
    assert np.abs(a.normals[ia] - b.normals[ib]).max() < 2e-3


def test_ground_catches_downward_rays():
    t = Tracer(None, Ground(-2.0))
    o = np.array([[0.0, 0.0, 5.0]] * 3)
    d = np.array([[0.0, -0.1, -1.0], [0.0, 0.5, -1.0], [0.0, 0.0, -1.0]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    assert t.occluded(o, d).tolist() == [True, False, True]  # down: the ground; up: nothing; along: the sphere


# ---- the sum with visibility ------------------------------------------------------------------

def test_sphere_shadow_on_the_ground_is_the_cap_closed_form():
    # A constant map L, a Lambertian ground point at distance h under the unit sphere's centre:
    # the sphere hides the cap of half-angle asin(1/h) around the normal, E = pi L (1 - 1/h^2).
    env = constant_map(1.0, 512)
    h = 2.0
    tracer = Tracer(None, Ground(-h))
    from domega.shading import ShadingPoints

    pts = ShadingPoints(np.array([[0.0, 1.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]), positions=np.array([[0.0, -h, 0.0]]),
                        geometric_normals=np.array([[0.0, 1.0, 0.0]]))
    brdf = parse_brdf("lambert:albedo=1")
    exact = 1.0 - 1.0 / h ** 2
    errors = []
    for s in (1, 4):
        r = read(env)
        est, vis = visible_reference(r.quadrature, brdf, pts, tracer, cell_groups(env, r, s), aov=True)
        errors.append(abs(est.radiance[0, 0] - exact))
        assert np.isclose(vis[0], est.radiance[0, 0] / 1.0, rtol=1e-2)  # the AOV is E_visible / E
    # Cells of 0.7 degrees across the cap's rim: the centre ray errs < 1%; 2 x 2 strata less again.
    assert errors[0] < 1e-2 and errors[1] < errors[0]


def test_nothing_to_occlude_gives_the_reference():
    # Points on one triangle facing +Y, nothing else: every ray above it escapes.
    env = sky(64, 32)
    tri = mesh_from_arrays([[-1.0, 0, 1], [1, 0, 1], [0, 0, -1]], [[0, 1, 2]])
    tracer = Tracer(tri)
    from domega.shading import ShadingPoints

    rng = np.random.default_rng(3)
    n = len(rng.random(5))
    pos = np.column_stack([rng.uniform(-0.2, 0.2, n), np.zeros(n), rng.uniform(-0.2, 0.2, n)])
    view = rng.normal(size=(n, 3))
    view[:, 1] = np.abs(view[:, 1]) + 0.2
    pts = ShadingPoints(np.tile([0.0, 1.0, 0.0], (n, 1)), view, positions=pos, geometric_normals=np.tile([0.0, 1, 0], (n, 1)))
    brdf = parse_brdf("ggx:alpha=0.3")
    r = read(env)
    est, _ = visible_reference(r.quadrature, brdf, pts, tracer, cell_groups(env, r))
    assert np.allclose(est.radiance, reference(r.quadrature, brdf, pts).radiance, rtol=1e-12, atol=0)


def some(pts, count: int = 24):
    """``count`` of the points, spread over the image (mesh and ground alike)."""
    import dataclasses

    i = np.linspace(0, pts.size - 1, count).astype(int)
    return dataclasses.replace(pts, normals=pts.normals[i], view=pts.view[i], pixels=None, image_shape=None,
                               positions=pts.positions[i], geometric_normals=pts.geometric_normals[i])


def brute_force(quad, group_of, group_dirs, group_w, group_ptr, brdf, pts, tracer):
    out = np.zeros((pts.size, 3))
    for i in range(pts.size):
        o = tracer.shadow_origins(pts.positions[i:i + 1], pts.geometric_normals[i:i + 1])
        occ = tracer.occluded(np.repeat(o, len(group_dirs), axis=0), group_dirs)
        v = np.add.reduceat(group_w * ~occ, group_ptr[:-1])
        f = evaluate_brdf(brdf, pts.view[i], quad.directions, pts.normals[i])
        out[i] = (quad.irradiance * f * v[group_of][:, None]).sum(axis=0)
    return out


@pytest.mark.parametrize("model, s", [("box", 1), ("bilinear", 4)])
def test_visible_reference_equals_its_brute_force_twin(model, s):
    spot = shared_mesh("spot")
    env = sky(64, 32)
    scene = Scene(spot, ground=True)
    tracer = scene.tracer()
    pts = some(scene_points(scene, 12, "persp", tracer=tracer).points)
    brdf = parse_brdf("lambert:albedo=0.5+ggx:alpha=0.2")
    r = read(env, model)
    g = cell_groups(env, r, s)
    est, _ = visible_reference(r.quadrature, brdf, pts, tracer, g)
    twin = brute_force(r.quadrature, g.group_of, g.directions, g.weights, g.ptr, brdf, pts, tracer)
    assert np.allclose(est.radiance, twin, rtol=TWIN_RTOL, atol=1e-14)
    assert 0 < est.shadow_rays and (est.radiance <= reference(r.quadrature, brdf, pts).radiance + 1e-12).all()


def test_light_sets_with_visibility_equal_their_twin():
    from domega.api import build_lights

    spot = shared_mesh("spot")
    env = sky(64, 32)
    scene = Scene(spot, ground=True)
    tracer = scene.tracer()
    pts = some(scene_points(scene, 12, "persp", tracer=tracer).points)
    brdf = parse_brdf("lambert:albedo=0.5")
    for method, name, s in (("grid", "eq16-dirac", 1), ("median_cut", "eq18-box-point", 9)):
        lights = build_lights(env, method, 16)
        est, _ = estimate_visible(name, env, brdf, pts, tracer, lights, samples=s)
        dirs = lights.directions if name == "eq16-dirac" else env.directions[lights.selection.representative]
        from domega.environment import Quadrature

        q = Quadrature(dirs, lights.power, "lights", method)
        g = light_groups(lights, dirs, env, s)
        twin = brute_force(q, g.group_of, g.directions, g.weights, g.ptr, brdf, pts, tracer)
        assert np.allclose(est.radiance, twin, rtol=TWIN_RTOL, atol=1e-14)
        if s > 1:  # soft: fractions strictly between 0 and 1 somewhere
            from domega.estimator.visibility import block_visibility

            o = tracer.shadow_origins(pts.positions, pts.geometric_normals)
            v, _ = block_visibility(pts.normals, o, np.einsum("pc,pc->p", pts.normals, pts.view), tracer, g)
            assert ((v > 0) & (v < 1)).any()


def test_cut_with_visibility_runs_on_a_mesh():
    # Refused until issue 15 item 3 built it; its tests are tests/test_cut_visibility.py.
    spot = shared_mesh("spot")
    scene = Scene(spot)
    pts = scene_points(scene, 8, "persp").points
    est, _ = estimate_visible("cut", sky(32, 16), parse_brdf("lambert"), pts, scene.tracer())
    assert est.estimator == "cut" and est.shadow_rays > 0 and np.isfinite(est.radiance).all()


# ---- API and CLI -------------------------------------------------------------------------------

def test_api_render_of_a_scene():
    import domega

    spot = shared_mesh("spot")
    r = domega.render(sky(64, 32), "lambert:albedo=0.5", res=16, scene=Scene(spot, ground=True), spp=2)
    assert r.image.shape == (16, 16, 3) and set(r.aovs) == {"normal", "depth", "visibility", "mask"}
    assert r.estimate.shadow_rays > 0 and (r.aovs["visibility"] <= 1 + 1e-12).all()
    assert (r.aovs["mask"] == 1).mean() > 0.3  # the ground fills the lower half


def test_cli_render_mesh_writes_named_channels(cli, tmp_path):
    import OpenImageIO as oiio

    spot = MESH_DIR / "spot.obj"
    if not spot.exists():
        pytest.skip("shared meshes absent")
    env = tmp_path / "sky.exr"
    from domega.environment.io import save_environment

    save_environment(env, sky(64, 32))
    out = tmp_path / "spot.exr"
    r = cli("render", env, "--brdf", "lambert:albedo=0.5", "--mesh", spot, "--ground", "--ground-brdf",
            "lambert:albedo=0.3", "--res", "16", "--look-from", "0,1,4", "--fov", "35", "-o", out, "--png",
            tmp_path / "spot.png")
    assert r.code == 0, r.err
    spec = oiio.ImageInput.open(str(out)).spec()
    assert {"R", "G", "B", "normal.X", "normal.Y", "normal.Z", "depth", "visibility", "mask"} == set(spec.channelnames)
    assert (tmp_path / "spot.png").exists()


@pytest.mark.parametrize("flags, match", [
    (["--look-from", "1,2"], "--look-from must be three"),
    (["--visibility-samples", "3"], "--visibility-samples must be a square"),
    (["--ground-brdf", "lambert"], "--ground-brdf needs --ground"),
    (["--estimator", "mis-balance"], "no visibility path"),
    (["--spp", "0"], "--spp"),
])
def test_cli_bad_scene_flags(cli, tmp_path, flags, match):
    spot = MESH_DIR / "spot.obj"
    if not spot.exists():
        pytest.skip("shared meshes absent")
    from domega.environment.io import save_environment

    env = save_environment(tmp_path / "sky.exr", sky(32, 16))
    r = cli("render", env, "--brdf", "lambert", "--mesh", spot, "--res", "8", "-o", tmp_path / "o.exr", *flags)
    assert r.code == 2 and match in r.err and r.err.count("\n") == 1, r.err


def test_cli_bad_mesh_is_one_line(cli, tmp_path):
    bad = tmp_path / "nan.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    from domega.environment.io import save_environment

    env = save_environment(tmp_path / "sky.exr", sky(32, 16))
    r = cli("render", env, "--brdf", "lambert", "--mesh", bad, "-o", tmp_path / "o.exr")
    assert r.code == 2 and "nan.obj" in r.err and r.err.startswith("domega: error:")


def test_camera_inside_the_mesh_warns():
    import domega

    v, f = cube()
    scene = Scene(mesh_from_arrays(v * 3.0, f), Camera("persp", (0.0, 0.0, 0.0), (0.0, 0.0, -1.0)))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        domega.render(constant_map(1.0, 32), "lambert", res=4, scene=scene)
    assert any(issubclass(x.category, DomegaWarning) and "inside the mesh" in str(x.message) for x in w)


@pytest.mark.slow
def test_a_mesh_of_a_million_triangles_renders_the_sphere(tmp_path):
    # 1.3e6 faces: an icosphere of radius 1 shades (almost) as the analytic unit sphere under the
    # same camera, and a convex mesh shadows nothing above its horizon.
    import trimesh

    import domega

    ico = trimesh.creation.icosphere(8)
    path = tmp_path / "ico.ply"
    ico.export(path)
    mesh = load_mesh(path)
    assert mesh.triangle_count > 1_000_000
    env = sky(64, 32)
    cam = default_camera(Scene(), "persp")
    a = domega.render(env, "lambert:albedo=0.8", res=24, scene=Scene(mesh, cam))
    b = domega.render(env, "lambert:albedo=0.8", res=24, camera="persp")
    inner = (a.aovs["mask"] == 1) & (b.aovs["mask"] == 1)
    from domega.analysis.mitsuba import interior_of

    inner = interior_of(inner)
    # Faceting (sagitta ~3e-5) and the grazing cells near the horizon: well under 1%.
    assert np.abs(a.image[inner] / b.image[inner] - 1.0).max() < 1e-2


def test_flags_a_scene_cannot_use_are_refused_not_ignored():
    # --fov on an orthographic camera, --visibility-samples with nothing that shadows, --ground-brdf
    # without a ground: each would be silently ignored, so each is an error naming the flag.
    import domega

    env = sky(32, 16)
    with pytest.raises(DomegaError, match="--fov"):
        default_camera(Scene(None, None, None), "ortho", fov_deg=40.0)
    with pytest.raises(DomegaError, match="--visibility-samples"):
        domega.render(env, "lambert:albedo=0.5", res=8, visibility_samples=4)
    with pytest.raises(DomegaError, match="--ground-brdf"):
        domega.render(env, "lambert:albedo=0.5", res=8, ground_brdf="lambert:albedo=0.2")
    ortho = default_camera(Scene(None, None, None), "ortho")  # no --fov: the sphere's own framing
    assert ortho.kind == "ortho" and ortho.half_width == 1.0
