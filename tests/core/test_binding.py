"""The binding's own contract: what each byte buffer must be, what a caller
writing to its arrays while a build runs (the GIL released) can and cannot
do, and one build per Scene object however many threads call __init__."""

import os
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

import _core
from scenes import build, camera_looking_down, diffuse, emitter, quad, render

HERE = os.path.dirname(os.path.abspath(__file__))
ADDON = os.path.join(os.path.dirname(os.path.dirname(HERE)), "addon")


def grid(n, z=0.0):
    """n x n quads of a floor, 2 n^2 triangles, vertices shared."""
    xs = np.linspace(-1, 1, n + 1, dtype=np.float32)
    X, Y = np.meshgrid(xs, xs)
    V = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z, np.float32)], axis=1).astype(np.float32)
    i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
    a, b, c, d = i, i + 1, i + n + 2, i + n + 1
    T = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, np.ascontiguousarray(T, np.int32)


def lit_floor(**kw):
    v, t = quad(-1, 1, -1, 1, 0.0)
    e, et = quad(-0.3, 0.3, -0.3, 0.3, 1.0, flip=True)
    return build([(v, t, 0), (e, et, 1)], [diffuse(0.5), emitter(4.0)], camera=camera_looking_down(2.0, 1.0),
                 size=(8, 8), seed=1, **kw)


# ---- dtypes of the byte buffers ----------------------------------------------------

@pytest.mark.parametrize("dtype", [np.int32, np.float32, np.int8, bool])
def test_tri_flags_of_another_dtype_is_a_type_error_naming_it(dtype):
    """An int32 array of one flag a triangle has 4 bytes a triangle: read as
    bytes it would hide the wrong triangles; a bool array holds no VIS_* bits."""
    with pytest.raises(TypeError, match="tri_flags"):
        lit_floor(tri_flags=np.full(4, 31, dtype))
    with pytest.raises(TypeError, match="tri_flags"):
        lit_floor(tri_flags=np.full(1, 31, dtype) if dtype is not bool else np.ones(1, bool))


def test_tri_flags_uint8_and_bytes_are_read():
    flags = np.full(4, 31, np.uint8)
    flags[2:] = 31 & ~1  # the emitter hidden from the camera
    a = render(lit_floor(tri_flags=flags), 8, 8, 4)
    b = render(lit_floor(tri_flags=flags.tobytes()), 8, 8, 4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, render(lit_floor(), 8, 8, 4))


@pytest.mark.parametrize("dtype", [np.int32, np.float32, np.int16, np.int8])
def test_active_of_another_dtype_is_a_type_error_naming_it(dtype):
    """An int32 mask of ones, read as bytes, is 1, 0, 0, 0, ...: three pixels
    in four silently left unrendered."""
    scene = lit_floor()
    out = np.zeros((8, 8, 4), np.float32)
    with pytest.raises(TypeError, match="active"):
        scene.render_tile(0, 0, 8, 8, 0, 1, out, None, np.ones(64, dtype))


def test_active_uint8_bool_and_bytes_render_alike():
    scene = lit_floor()
    mask = np.zeros((8, 8), bool)
    mask[::2, 1::3] = True
    outs = []
    for active in (mask, mask.astype(np.uint8), mask.astype(np.uint8).tobytes()):
        out = np.full((8, 8, 4), -1.0, np.float32)
        scene.render_tile(0, 0, 8, 8, 0, 2, out, None, active)
        outs.append(out)
    np.testing.assert_array_equal(outs[0], outs[1])
    np.testing.assert_array_equal(outs[0], outs[2])
    assert np.all(outs[0][mask][..., 3] == 1.0) and np.all(outs[0][~mask] == -1.0)  # left as they were


def test_active_too_short_or_not_a_buffer():
    scene = lit_floor()
    out = np.zeros((8, 8, 4), np.float32)
    with pytest.raises(ValueError, match="active"):
        scene.render_tile(0, 0, 8, 8, 0, 1, out, None, np.ones(63, np.uint8))
    with pytest.raises(TypeError, match="active"):
        scene.render_tile(0, 0, 8, 8, 0, 1, out, None, [1] * 64)


# ---- arrays written while the GIL is released ----------------------------------

# Runs in a child process: an index read past validation can crash it.
# A Python thread flips one entry of an index array between a valid value
# and one far out of range while the main thread builds scenes from it (the
# build releases the GIL, so the writer runs during it). Every build must
# either see the bad value and raise ValueError, or see the good one and
# build a scene that never reads the bad one.
RACE = textwrap.dedent("""
    import sys, threading, time
    import numpy as np
    sys.path[:0] = [{addon!r}, {here!r}]
    import _core
    from scenes import camera_looking_down, diffuse
    from test_binding import grid

    which = sys.argv[1]
    V, T = grid(300)
    TM = np.zeros(len(T), np.int32)
    M = np.array([diffuse(0.5)] * 2, np.float32)
    args = dict(L=np.zeros((0, _core.LIGHT_FLOATS), np.float32), cam=camera_looking_down(2.0, 1.0),
                W=np.zeros(3, np.float32))
    target, k, good, bad = {{
        "vertex": (T, (len(T) // 2, 1), T[len(T) // 2, 1], 1 << 30),
        "material": (TM, len(TM) // 2, 1, 1 << 30),
        "instance vertex": (T, (len(T) // 2, 1), T[len(T) // 2, 1], 1 << 30),
    }}[which]
    stop = False

    def writer():  # sleep(0) lets the GIL go in either state
        while not stop:
            target[k] = bad
            time.sleep(0)
            target[k] = good
            time.sleep(0)

    w = threading.Thread(target=writer)
    w.start()
    built = refused = 0
    try:
        for _ in range(60):
            try:
                if which.startswith("instance"):
                    s = _core.Scene(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros(0, np.int32),
                                    M, args["L"], args["cam"], args["W"], 4, 4, meshes=[(V, T, TM)],
                                    instance_mesh=np.zeros(2, np.int32),
                                    instance_transforms=np.array([[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, z]
                                                                  for z in (0, -1)], np.float32))
                else:
                    s = _core.Scene(V, T, TM, M, args["L"], args["cam"], args["W"], 4, 4)
                assert s.stats()["triangles"] > 0
                built += 1
            except ValueError as e:
                assert "out of range" in str(e), e
                refused += 1
    finally:
        stop = True
        w.join()
    print(built, refused)
""")


@pytest.mark.parametrize("which", ["vertex", "material", "instance vertex"])
def test_indices_written_during_the_build_are_never_read_unvalidated(which):
    """Triangle indices and material indices are validated, then read again
    while the GIL is released: what is read must be what was validated (a
    copy), or a concurrent write indexes out of bounds. Before the copy, the
    child crashed (SIGSEGV) within a few builds."""
    script = RACE.format(addon=ADDON, here=HERE)
    r = subprocess.run([sys.executable, "-c", script, which], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    built, refused = map(int, r.stdout.split())
    assert built + refused == 60


# ---- concurrent __init__ of one object ----------------------------------------------

V_BIG, T_BIG = grid(160)  # 51200 triangles: a build long enough that two calls overlap
BIG_ARGS = (V_BIG, T_BIG, np.zeros(len(T_BIG), np.int32), diffuse(0.5)[None],
            np.zeros((0, _core.LIGHT_FLOATS), np.float32), camera_looking_down(2.0, 1.0), np.zeros(3, np.float32), 4, 4)


def concurrent_init():
    """Two threads, released together by a barrier, call __init__ on one
    new Scene; returns what each got."""
    s = _core.Scene.__new__(_core.Scene)
    barrier = threading.Barrier(2)
    results = []

    def init():
        barrier.wait()
        try:
            s.__init__(*BIG_ARGS)
            results.append("built")
        except RuntimeError as e:
            results.append(str(e))
    threads = [threading.Thread(target=init) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return s, sorted(results)


def test_concurrent_init_of_one_scene_builds_it_once():
    """Both calls saw the object unbuilt (the build releases the GIL) and
    both built it: ['built', 'built'], the scene published first leaked.
    Now one builds, the other raises, whichever comes second."""
    for _ in range(4):
        s, results = concurrent_init()
        assert results == ["Scene is immutable once built", "built"], results
        assert s.stats()["triangles"] == len(T_BIG)
        assert render(s, 4, 4, 1)[..., 3].min() == 1.0


def test_concurrent_init_does_not_leak():
    """The loser's scene is freed: resident memory over the rounds grows by
    far less than one scene a round (each leaked one was 3.2 MB)."""
    from test_extremes import resident_bytes

    scene_bytes = _core.Scene(*BIG_ARGS).stats()["bytes"]
    assert scene_bytes > 2_000_000
    for _ in range(3):
        concurrent_init()
    before = resident_bytes()
    rounds = 12
    for _ in range(rounds):
        concurrent_init()
    grown = resident_bytes() - before
    assert grown < 0.25 * rounds * scene_bytes, (grown, scene_bytes)
