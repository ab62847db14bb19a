"""The core's object identities (Scene tri_object, instance_object,
object_ids, material_ids, material_aovs) and the passes that read them:
Object/Material Index, Cryptomatte slots, UV, shader AOVs; their validation."""

import numpy as np
import pytest

import _core
from scenes import build, camera_looking_down, diffuse, quad

N = 8  # pixels a side; the camera sees x, y in [-0.5, 0.5], so x = 0 is a pixel edge


def halves(x_split=0.0, **kw):
    """Two quads filling the view, split at x_split: Left (object 0,
    material 0), Right (object 1, material 1); the camera 1 above."""
    lv, lt = quad(-1, x_split, -1, 1, 0.0)
    rv, rt = quad(x_split, 1, -1, 1, 0.0)
    ids = dict(tri_object=np.array([0, 0, 1, 1], np.int32),
               object_ids=np.array([[5, 1.5, 2.5, 0], [9, -3.0, 2.5, 0]], np.float32),
               material_ids=np.array([[3, 7.0], [7, 8.0]], np.float32))
    return build([(lv, lt, 0), (rv, rt, 1)], [diffuse(0.5), diffuse(0.5)], camera=camera_looking_down(1.0, 0.5),
                 size=(N, N), **{**ids, **kw})


def tile(scene, samples, start=0, **bufs):
    out = np.empty((N, N, 4), np.float32)
    scene.render_tile(0, 0, N, N, start, samples, out, **bufs)
    return bufs


def test_index_passes_are_the_rows_pass_index():
    sc = halves()
    b = tile(sc, 4, object_index=np.full((N, N), -1, np.float32), material_index=np.full((N, N), -1, np.float32))
    np.testing.assert_array_equal(b["object_index"][:, :4], 5.0)
    np.testing.assert_array_equal(b["object_index"][:, 4:], 9.0)
    np.testing.assert_array_equal(b["material_index"][:, :4], 3.0)
    np.testing.assert_array_equal(b["material_index"][:, 4:], 7.0)


def test_cryptomatte_slots_sum_in_place_and_overflow_into_the_last():
    """Each sample adds 1 to its id's slot; a second call adds to the first's
    sums. With the split inside a column of pixels both ids share them; with
    one slot the second id's weight goes to the first's slot (Cycles' rule)."""
    sc = halves(x_split=1.0 / 16)   # mid-pixel: column 4 is half Left, half Right
    crypto = np.zeros((N, N, 2, 2), np.float32)
    tile(sc, 16, crypto_object=crypto, crypto_material=np.zeros_like(crypto), crypto_slots=2)
    tile(sc, 16, start=16, crypto_object=crypto, crypto_slots=2)
    np.testing.assert_array_equal(crypto[:, :4, 0], np.broadcast_to([1.5, 32], (N, 4, 2)))
    np.testing.assert_array_equal(crypto[:, 5:, 0], np.broadcast_to([-3.0, 32], (N, 3, 2)))
    np.testing.assert_array_equal(crypto[:, 5:, 1], 0.0)      # one id: the second slot empty
    edge = crypto[:, 4]
    assert set(np.unique(edge[..., 0])) == {1.5, -3.0}
    np.testing.assert_array_equal(edge[..., 1].sum(axis=-1), 32)
    assert np.all(edge[..., 1] > 4)  # both halves seen by many of the 32 samples
    one = np.zeros((N, N, 1, 2), np.float32)
    tile(sc, 16, crypto_object=one, crypto_slots=1)
    np.testing.assert_array_equal(one[..., 0, 1], 16)
    assert np.all(np.isin(one[:, 4, 0, 0], (1.5, -3.0)))


def test_uv_and_aovs_read_the_rows():
    """UV is (u, v, 1) only where the object's row says it has a UV map;
    AOVs are the material's row, 0 on a miss."""
    lv, lt = quad(-1, 0, -1, 1, 0.0)
    rv, rt = quad(0, 1, -1, 1, 0.0)
    uvs = np.tile(np.array([0.25, 0.75] * 3, np.float32), (4, 1))
    objects = np.array([[0, 1, 1, 1], [0, 2, 2, 0]], np.float32)
    sc = build([(lv, lt, 0), (rv, rt, 1)], [diffuse(0.5), diffuse(0.5)], camera=camera_looking_down(1.0, 0.5),
               size=(N, N), uvs=uvs, tri_object=np.array([0, 0, 1, 1], np.int32), object_ids=objects,
               material_ids=np.zeros((2, 2), np.float32),
               material_aovs=np.array([[0.5, 1, 2, 3, 1], [0, 0, 0, 0, 0]], np.float32))
    b = tile(sc, 4, uv=np.empty((N, N, 3), np.float32), aovs=np.empty((N, N, 5), np.float32))
    np.testing.assert_allclose(b["uv"][:, :4], np.broadcast_to([0.25, 0.75, 1.0], (N, 4, 3)), rtol=1e-6)
    np.testing.assert_array_equal(b["uv"][:, 4:], 0.0)
    np.testing.assert_array_equal(b["aovs"][:, :4], np.broadcast_to([0.5, 1, 2, 3, 1], (N, 4, 5)))
    np.testing.assert_array_equal(b["aovs"][:, 4:], 0.0)


def test_instances_take_their_own_row():
    v, t = quad(-1, 1, -1, 1, 0.0)
    eye = np.array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0], np.float32)
    sc = build([], [diffuse(0.5)], camera=camera_looking_down(1.0, 0.5), size=(N, N),
               meshes=[(v, t, np.zeros(2, np.int32))], instance_mesh=np.zeros(2, np.int32),
               instance_transforms=np.stack([eye, eye + np.array([0] * 11 + [-1], np.float32)]),
               tri_object=np.zeros(0, np.int32), instance_object=np.array([1, 0], np.int32),
               object_ids=np.array([[2, 1, 1, 0], [6, 1, 1, 0]], np.float32),
               material_ids=np.zeros((1, 2), np.float32))
    b = tile(sc, 1, object_index=np.empty((N, N), np.float32))
    np.testing.assert_array_equal(b["object_index"], 6.0)  # the upper instance, row 1


def test_bad_identities_are_refused():
    with pytest.raises(ValueError, match="tri_object: row 2"):
        halves(tri_object=np.array([0, 0, 1, 2], np.int32))
    with pytest.raises(ValueError, match="tri_object: 3 items"):
        halves(tri_object=np.array([0, 0, 1], np.int32))
    with pytest.raises(ValueError, match="material_ids: 1 rows"):
        halves(material_ids=np.zeros((1, 2), np.float32))
    with pytest.raises(ValueError, match="non-finite"):
        halves(object_ids=np.array([[5, np.nan, 0, 0], [9, 1, 1, 0]], np.float32))
    with pytest.raises(TypeError, match="go together"):
        build([(*quad(-1, 1, -1, 1, 0.0), 0)], [diffuse(0.5)], object_ids=np.zeros((1, 4), np.float32))
    sc = halves()
    with pytest.raises(ValueError, match="crypto_slots"):
        tile(sc, 1, crypto_object=np.zeros((N, N, 2, 2), np.float32))
    with pytest.raises(ValueError, match="crypto_object"):
        tile(sc, 1, crypto_object=np.zeros((N, N, 1, 2), np.float32), crypto_slots=2)
    assert _core is not None


def _aov_program(code, nregs):
    """One program of svm.h's layout with no lobe, normal or weights, its
    code (no constants) ending in SVM_END."""
    header = [nregs, 0, len(code) + 1] + [-1] * (2 * _core.MAX_LOBES) + [-1, 0, -1, -1]
    assert len(header) == _core.SVM_HEADER
    return np.array(header + code + [0], np.int32)


SVM_INPUT, SVM_AOV_VALUE, SVM_AOV_COLOR, IN_UV, IN_POSITION = 1, 39, 40, 0, 1


def test_aov_programs_write_the_hits_values():
    """Left's AOV program writes its position's x as value AOV 0 and its UV
    as colour AOV 1-4 (alpha 1), and one index past the AOVs (skipped);
    Right has none. Each pixel's mean x is its centre's within 5 standard
    errors of a filter no wider than 1.5 px; UV is constant."""
    lv, lt = quad(-1, 0, -1, 1, 0.0)
    rv, rt = quad(0, 1, -1, 1, 0.0)
    uvs = np.tile(np.array([0.25, 0.75] * 3, np.float32), (4, 1))
    code = [SVM_INPUT, IN_POSITION, 0, SVM_INPUT, IN_UV, 3, SVM_AOV_VALUE, 0, 0, SVM_AOV_COLOR, 1, 3,
            SVM_AOV_VALUE, 5, 0]
    program = _aov_program(code, 6)
    sc = build([(lv, lt, 0), (rv, rt, 1)], [diffuse(0.5), diffuse(0.5)], camera=camera_looking_down(1.0, 0.5),
               size=(N, N), uvs=uvs, tri_object=np.array([0, 0, 1, 1], np.int32),
               object_ids=np.zeros((2, 4), np.float32), material_ids=np.zeros((2, 2), np.float32),
               material_aovs=np.zeros((2, 5), np.float32),
               aov_programs=(np.array([0, -1], np.int32), program))
    spp = 64
    b = tile(sc, spp, aovs=np.empty((N, N, 5), np.float32))
    centre = -0.5 + (np.arange(N) + 0.5) / N
    se = 0.75 / N / np.sqrt(spp)  # the largest spread of a point within +-0.75 px
    np.testing.assert_allclose(b["aovs"][:, :4, 0], np.broadcast_to(centre[:4], (N, 4)), atol=5 * se)
    np.testing.assert_allclose(b["aovs"][:, :4, 1:], np.broadcast_to([0.25, 0.75, 0.0, 1.0], (N, 4, 4)),
                               rtol=1e-5)
    np.testing.assert_array_equal(b["aovs"][:, 4:], 0.0)


def test_bad_aov_programs_are_refused():
    ok = _aov_program([SVM_AOV_VALUE, 0, 0], 3)
    with pytest.raises(ValueError, match="aov_programs: more offsets than materials"):
        halves(material_aovs=np.zeros((2, 1), np.float32), aov_programs=(np.zeros(3, np.int32), ok))
    with pytest.raises(ValueError, match="aov_programs: register out of range"):
        halves(material_aovs=np.zeros((2, 1), np.float32),
               aov_programs=(np.array([0, -1], np.int32), _aov_program([SVM_AOV_VALUE, 0, 7], 3)))
