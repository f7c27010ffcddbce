"""Occupancy-map layer: ROS map_server I/O, the rasteriser, built-in and procedural maps."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from platoon_env.config._validate import ConfigError
from platoon_env.maps import (
    BUILTIN_MAPS,
    FloorPlan,
    MapBuilder,
    MapFormatError,
    OccupancyMap,
    builtin_map,
    builtin_route,
    builtin_routes,
    generate_map,
    load_ros_map,
    polyline_length,
    ros_occupancy_values,
    route_clearance_m,
    sample_route,
    save_probability_map,
    save_ros_map,
)
from platoon_env.maps.draw import route_edges

CLEARANCE_M = 1.5
FILLET_M = 2.0


# ---------------------------------------------------------------------------------- helpers
def write_map(tmp_path: Path, pixels: np.ndarray | None = None, *, image_file: str = "m.pgm",
              raw: bytes | None = None, **fields) -> Path:
    """A map YAML + P5 image (``pixels`` top row first, uint8) in ``tmp_path``; ``fields`` override YAML."""
    if raw is None:
        pix = np.array([[0, 254, 205, 100], [254, 254, 0, 255], [205, 0, 254, 30]], dtype=np.uint8) \
            if pixels is None else pixels
        raw = f"P5\n{pix.shape[1]} {pix.shape[0]}\n255\n".encode() + pix.tobytes()
    (tmp_path / image_file).write_bytes(raw)
    doc = {"image": image_file, "resolution": 0.05, "origin": "[0.0, 0.0, 0.0]", "negate": 0,
           "occupied_thresh": 0.65, "free_thresh": 0.196}
    doc.update(fields)
    text = "".join(f"{k}: {v}\n" for k, v in doc.items() if v is not None)
    path = tmp_path / "m.yaml"
    path.write_text(text)
    return path


def expected_trinary(pix: np.ndarray, negate: bool = False, maxval: int = 255) -> np.ndarray:
    """map_server's rule, written out independently: ROS values (image row order)."""
    p = pix / maxval if negate else (maxval - pix) / maxval
    return np.where(p > 0.65, 100, np.where(p < 0.196, 0, -1))


def perpendicular_width_m(occ_map: OccupancyMap, points: np.ndarray, closed: bool, step_m: float = 0.25,
                          reach_m: float = 6.0) -> np.ndarray:
    """Free extent across the route (left + right, to the first blocked cell) at samples along each edge."""
    a, b = route_edges(points, closed)
    widths = []
    ray = np.arange(0.0, reach_m, occ_map.resolution_m / 2)
    for p, q in zip(a, b, strict=True):
        length = float(np.hypot(*(q - p)))
        d = (q - p) / length
        n = np.array([-d[1], d[0]])
        s = np.arange(0.0, length, step_m)
        base = p + s[:, None] * d
        total = np.zeros(len(s))
        for sign in (1.0, -1.0):
            pts = base[:, None, :] + sign * ray[None, :, None] * n
            hit = occ_map.is_blocked(pts)
            first = np.where(hit.any(axis=1), hit.argmax(axis=1), len(ray))
            total += ray[np.minimum(first, len(ray) - 1)]
        widths.append(total)
    return np.concatenate(widths)


# ---------------------------------------------------------------------------------- ROS reading
def test_trinary_semantics_and_row_flip(tmp_path):
    pix = np.array([[0, 254, 205, 100], [254, 254, 0, 255], [205, 0, 254, 30]], dtype=np.uint8)
    m = load_ros_map(write_map(tmp_path, pix, origin="[-1.5, 2.0, 0.0]", resolution=0.1))
    exp = np.flipud(expected_trinary(pix.astype(float)))  # image top row = max y = last map row
    assert m.shape == (3, 4) and m.resolution_m == 0.1 and m.origin_xy_m == (-1.5, 2.0)
    assert np.array_equal(m.occupied, exp == 100)
    assert np.array_equal(m.unknown, exp == -1)
    assert m.name == "m"
    assert np.array_equal(ros_occupancy_values(tmp_path / "m.yaml"), exp)
    # the image's top-left pixel (occupied) is the cell at the largest y, smallest x
    assert m.is_blocked(np.array([-1.45, 2.25]))
    assert m.occupied[2, 0]


def test_threshold_boundaries_are_strict(tmp_path):
    # p = (255 - pixel) / 255; pixel 89 -> p = 0.6510 > 0.65 occupied; 90 -> 0.647 unknown;
    # 205 -> 0.19608 (not < 0.196): unknown; 206 -> 0.1922 free
    pix = np.array([[89, 90, 205, 206]], dtype=np.uint8)
    v = ros_occupancy_values(write_map(tmp_path, pix))
    assert v.tolist() == [[100, -1, -1, 0]]
    # thresholds chosen exactly at a grey level: p == thresh is neither occupied nor free
    v = ros_occupancy_values(write_map(tmp_path, np.array([[51, 204]], dtype=np.uint8),
                                       occupied_thresh=0.8, free_thresh=0.2))
    assert v.tolist() == [[-1, -1]]


def test_negate(tmp_path):
    pix = np.array([[0, 254, 205, 100, 255]], dtype=np.uint8)
    v = ros_occupancy_values(write_map(tmp_path, pix, negate=1))
    assert np.array_equal(v, expected_trinary(pix.astype(float), negate=True))
    assert v.tolist() == [[0, 100, 100, -1, 100]]


def test_pgm_16bit_ascii_and_comments(tmp_path):
    pix16 = np.array([[0, 65535, 30000], [60000, 1000, 52000]], dtype=">u2")
    raw = b"P5\n# a comment\n3 2\n# another\n65535\n" + pix16.tobytes()
    v = ros_occupancy_values(write_map(tmp_path, raw=raw))
    assert np.array_equal(v, np.flipud(expected_trinary(pix16.astype(float), maxval=65535)))
    raw = b"P2\n3 2\n255\n0 254 205\n# row two\n100 255 30\n"
    v = ros_occupancy_values(write_map(tmp_path, raw=raw))
    assert np.array_equal(v, np.flipud(expected_trinary(np.array([[0, 254, 205], [100, 255, 30]], float))))
    raw = b"P2 2 1 15 0 15\n"  # maxval 15: p = (15 - pixel) / 15
    assert ros_occupancy_values(write_map(tmp_path, raw=raw)).tolist() == [[100, 0]]


def test_scale_and_raw_modes(tmp_path):
    pix = np.array([[0, 254, 128, 160]], dtype=np.uint8)
    v = ros_occupancy_values(write_map(tmp_path, pix, mode="scale"))
    p = (255 - pix[0, 2:].astype(float)) / 255
    assert v[0, :2].tolist() == [100, 0]
    assert v[0, 2:].tolist() == [int(1 + 98 * (q - 0.196) / (0.65 - 0.196)) for q in p]
    m = load_ros_map(tmp_path / "m.yaml")
    assert m.occupied[0].tolist() == [True, False, False, False]
    assert m.unknown[0].tolist() == [False, False, True, True]  # graded costs are blocked like unknown
    raw = np.array([[0, 100, 255, 40, 80]], dtype=np.uint8)
    v = ros_occupancy_values(write_map(tmp_path, raw, mode="raw", negate=1))  # negate ignored in raw mode
    assert v.tolist() == [[0, 100, -1, 40, 80]]
    m = load_ros_map(tmp_path / "m.yaml")
    assert m.occupied[0].tolist() == [False, True, False, False, True]
    assert m.unknown[0].tolist() == [False, False, True, True, False]


def test_png_via_pillow(tmp_path):
    image_mod = pytest.importorskip("PIL.Image")
    grey = np.array([[0, 254, 205], [254, 100, 0]], dtype=np.uint8)
    image_mod.fromarray(grey, mode="L").save(tmp_path / "g.png")
    v = ros_occupancy_values(write_map(tmp_path, image_file="g.png", raw=(tmp_path / "g.png").read_bytes()))
    assert np.array_equal(v, np.flipud(expected_trinary(grey.astype(float))))
    rgb = np.stack([grey, grey, grey], axis=2).astype(np.uint8)
    rgb[0, 0] = (30, 0, 0)  # mean 10 -> occupied
    image_mod.fromarray(rgb, mode="RGB").save(tmp_path / "c.png")
    m = load_ros_map(write_map(tmp_path, image_file="c.png", raw=(tmp_path / "c.png").read_bytes()))
    assert np.array_equal(m.occupied, np.flipud(expected_trinary(grey.astype(float)) == 100))


def test_png_without_pillow_is_a_clear_error(tmp_path, monkeypatch):
    path = write_map(tmp_path, image_file="x.png", raw=b"\x89PNG\r\n\x1a\n")
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(MapFormatError, match="Pillow") as exc:
        load_ros_map(path)
    assert "x.png" in str(exc.value) and "m.yaml" in str(exc.value)


def test_absolute_image_path(tmp_path):
    sub = tmp_path / "img"
    sub.mkdir()
    pix = np.array([[0, 254]], dtype=np.uint8)
    (sub / "a.pgm").write_bytes(b"P5 2 1 255\n" + pix.tobytes())
    path = write_map(tmp_path, image=str(sub / "a.pgm"))
    assert load_ros_map(path).occupied.tolist() == [[True, False]]


# ---------------------------------------------------------------------------------- malformed input
_P5_4x3 = b"P5\n4 3\n255\n"

MALFORMED = {
    # id: (yaml overrides, raw image or None for a valid one, substrings the message must contain)
    "missing image": ({"image": None}, None, ["m.yaml", "'image'", "missing"]),
    "missing resolution": ({"resolution": None}, None, ["m.yaml", "'resolution'", "missing"]),
    "missing origin": ({"origin": None}, None, ["m.yaml", "'origin'"]),
    "missing negate": ({"negate": None}, None, ["m.yaml", "'negate'"]),
    "missing occupied_thresh": ({"occupied_thresh": None}, None, ["m.yaml", "'occupied_thresh'"]),
    "missing free_thresh": ({"free_thresh": None}, None, ["m.yaml", "'free_thresh'"]),
    "resolution not a number": ({"resolution": "abc"}, None, ["m.yaml", "'resolution'", "'abc'"]),
    "resolution negative": ({"resolution": -0.05}, None, ["m.yaml", "'resolution'", "-0.05"]),
    "resolution zero": ({"resolution": 0}, None, ["'resolution'", "got 0"]),
    "resolution nan": ({"resolution": ".nan"}, None, ["'resolution'", "nan"]),
    "origin two values": ({"origin": "[0.0, 0.0]"}, None, ["'origin'", "[0.0, 0.0]"]),
    "origin not a list": ({"origin": "zero"}, None, ["'origin'", "'zero'"]),
    "origin yaw": ({"origin": "[0.0, 0.0, 0.5]"}, None, ["'origin'", "0.5", "not supported"]),
    "negate 2": ({"negate": 2}, None, ["'negate'", "2"]),
    "negate text": ({"negate": "yes_please"}, None, ["'negate'", "yes_please"]),
    "occupied_thresh > 1": ({"occupied_thresh": 1.5}, None, ["'occupied_thresh'", "1.5"]),
    "free_thresh < 0": ({"free_thresh": -0.1}, None, ["'free_thresh'", "-0.1"]),
    "free >= occupied": ({"free_thresh": 0.7}, None, ["'free_thresh'", "0.7", "occupied_thresh"]),
    "thresh text": ({"occupied_thresh": "high"}, None, ["'occupied_thresh'", "'high'"]),
    "mode unknown": ({"mode": "fuzzy"}, None, ["'mode'", "'fuzzy'"]),
    "image not a string": ({"image": 42}, None, ["'image'", "42"]),
    "image file missing": ({"image": "nope.pgm"}, None, ["m.yaml", "'image'", "nope.pgm", "not found"]),
    "wrong magic P6": ({}, b"P6\n4 3\n255\n" + bytes(36), ["m.pgm", "'magic'", "P6"]),
    "wrong magic garbage": ({}, b"XX\x00\x01", ["m.pgm", "'magic'", "XX"]),
    "empty image": ({}, b"", ["m.pgm", "'magic'"]),
    "truncated raster": ({}, _P5_4x3 + bytes(7), ["m.pgm", "truncated", "width 4", "height 3", "has 7"]),
    "truncated header": ({}, b"P5\n4 3\n", ["m.pgm", "truncated", "'maxval'"]),
    "header ends at maxval": ({}, b"P5\n4 3\n255", ["m.pgm", "truncated", "'maxval'"]),
    "garbled height": ({}, b"P5\n4 abc\n255\n" + bytes(12), ["m.pgm", "'height'", "'abc'"]),
    "garbled width": ({}, b"P5\n-4 3\n255\n" + bytes(12), ["m.pgm", "'width'", "'-4'"]),
    "maxval zero": ({}, b"P5\n4 3\n0\n" + bytes(12), ["m.pgm", "'maxval'", "0"]),
    "maxval too big": ({}, b"P5\n4 3\n70000\n" + bytes(24), ["m.pgm", "'maxval'", "70000"]),
    "size mismatch": ({}, _P5_4x3 + bytes(12) + b"\x07\x07\x07", ["m.pgm", "size mismatch", "3 extra"]),
    "pixel above maxval": ({}, b"P5\n2 1\n100\n\x05\xc8", ["m.pgm", "200", "maxval"]),
    "P2 garbled pixel": ({}, b"P2\n2 2\n255\n0 1 x1 3\n", ["m.pgm", "'x1'"]),
    "P2 too few": ({}, b"P2\n2 2\n255\n0 1 2\n", ["m.pgm", "truncated", "has 3"]),
    "P2 too many": ({}, b"P2\n2 2\n255\n0 1 2 3 4\n", ["m.pgm", "size mismatch", "has 5"]),
    "P2 above maxval": ({}, b"P2\n2 1\n255\n0 300\n", ["m.pgm", "300"]),
    "raw value out of range": ({"mode": "raw"}, _P5_4x3 + bytes([150] * 12), ["m.pgm", "'raw'", "150"]),
}


@pytest.mark.parametrize("case", list(MALFORMED), ids=list(MALFORMED))
def test_malformed_inputs_raise_naming_field_and_value(tmp_path, case):
    overrides, raw, needles = MALFORMED[case]
    path = write_map(tmp_path, raw=raw, **overrides)
    with pytest.raises(MapFormatError) as exc:
        load_ros_map(path)
    assert isinstance(exc.value, ValueError) and isinstance(exc.value, ConfigError)
    msg = str(exc.value)
    for needle in needles:
        assert needle in msg, f"{needle!r} not in {msg!r}"


@pytest.mark.parametrize("text, needle", [("- a\n- b\n", "mapping"), ("image: [unclosed\n", "invalid YAML"),
                                          ("", "mapping")])
def test_malformed_yaml_documents(tmp_path, text, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(MapFormatError, match=needle) as exc:
        load_ros_map(path)
    assert "bad.yaml" in str(exc.value)


def test_missing_yaml_file(tmp_path):
    with pytest.raises(MapFormatError, match="not found") as exc:
        load_ros_map(tmp_path / "absent.yaml")
    assert "absent.yaml" in str(exc.value)


# ---------------------------------------------------------------------------------- ROS writing
@pytest.mark.parametrize("name", BUILTIN_MAPS)
def test_builtin_maps_round_trip_exactly(tmp_path, name):
    m = builtin_map(name)
    path = save_ros_map(m, tmp_path / f"{name}.yaml")
    back = load_ros_map(path)
    assert back.name == name
    assert back.shape == m.shape and back.resolution_m == m.resolution_m and back.origin_xy_m == m.origin_xy_m
    assert np.array_equal(back.occupied, m.occupied)
    assert back.unknown is None and m.unknown is None
    assert (tmp_path / f"{name}.pgm").read_bytes().startswith(b"P5\n")
    pix = np.unique(np.frombuffer((tmp_path / f"{name}.pgm").read_bytes()[-m.occupied.size:], np.uint8))
    assert set(pix.tolist()) <= {0, 254}


def test_round_trip_with_unknown_and_odd_origin(tmp_path):
    rng = np.random.default_rng(3)
    occ = rng.random((37, 23)) < 0.3
    unk = (rng.random((37, 23)) < 0.2) & ~occ
    m = OccupancyMap(occ, 0.025, (-12.345678901234, 0.1 + 0.2), unk, "x")
    path = save_ros_map(m, tmp_path / "deep" / "x.yaml", image_name="imgs/x_map.pgm")
    assert (tmp_path / "deep" / "imgs" / "x_map.pgm").is_file()
    back = load_ros_map(path)
    assert back.origin_xy_m == m.origin_xy_m and back.resolution_m == 0.025
    assert np.array_equal(back.occupied, occ) and np.array_equal(back.unknown, unk)
    pix = np.frombuffer((tmp_path / "deep" / "imgs" / "x_map.pgm").read_bytes()[-occ.size:], np.uint8)
    assert np.array_equal(np.flipud(pix.reshape(occ.shape)), np.where(occ, 0, np.where(unk, 205, 254)))


@settings(max_examples=25, deadline=None)
@given(occ=hnp.arrays(bool, hnp.array_shapes(min_dims=2, max_dims=2, min_side=1, max_side=12)),
       seed=st.integers(0, 2**32 - 1),
       ox=st.floats(-1e4, 1e4, allow_nan=False), oy=st.floats(-1e4, 1e4, allow_nan=False),
       res=st.floats(1e-3, 10.0, allow_nan=False))
def test_round_trip_property(tmp_path_factory, occ, seed, ox, oy, res):
    unk = (np.random.default_rng(seed).random(occ.shape) < 0.3) & ~occ
    m = OccupancyMap(occ, res, (ox, oy), unk)
    back = load_ros_map(save_ros_map(m, tmp_path_factory.mktemp("rt") / "p.yaml"))
    assert back.origin_xy_m == (ox, oy) and back.resolution_m == res
    assert np.array_equal(back.occupied, occ)
    assert np.array_equal(back.unknown if back.unknown is not None else np.zeros_like(occ), unk)


def test_probability_map_thresholds_read_back(tmp_path):
    p = np.linspace(0.0, 1.0, 20001)
    p = np.concatenate([p, [0.65, 0.196, 0.6500001, 0.1959999, 0.5, np.nan]])
    prob = np.resize(p, (1, p.size))
    prob = np.vstack([prob, prob[:, ::-1]])  # two rows: check the row flip too
    path = save_probability_map(prob, 0.2, (-3.0, 4.0), tmp_path / "slam.yaml")
    m = load_ros_map(path)
    assert m.resolution_m == 0.2 and m.origin_xy_m == (-3.0, 4.0) and m.shape == prob.shape
    q = np.where(np.isnan(prob), 0.5, prob)
    assert np.array_equal(m.occupied, q > 0.65)
    free = ~m.blocked
    assert np.array_equal(free, q < 0.196)
    assert np.array_equal(m.unknown, (q >= 0.196) & (q <= 0.65))
    # the pixels are round((1 - p) * 255), off by at most one grey level near a threshold
    raw = (tmp_path / "slam.pgm").read_bytes()
    pix = np.flipud(np.frombuffer(raw[-prob.size:], np.uint8).reshape(prob.shape)).astype(int)
    ideal = np.rint((1.0 - q) * 255).astype(int)
    assert np.abs(pix - ideal).max() <= 1
    far = (np.abs(q - 0.65) > 1 / 255) & (np.abs(q - 0.196) > 1 / 255)
    assert np.array_equal(pix[far], ideal[far])
    assert pix[0, -1] == 128  # NaN -> unknown grey
    text = path.read_text()
    assert "negate: 0" in text and "occupied_thresh: 0.65" in text and "free_thresh: 0.196" in text


@pytest.mark.parametrize("bad, needle", [(np.array([[0.2, 1.5]]), "1.5"), (np.array([[-0.1]]), "-0.1"),
                                         (np.array([[np.inf]]), "inf"), (np.zeros(3), "2-D")])
def test_probability_map_rejects_bad_values(tmp_path, bad, needle):
    with pytest.raises(MapFormatError, match="prob") as exc:
        save_probability_map(bad, 0.2, (0.0, 0.0), tmp_path / "p.yaml")
    assert needle in str(exc.value)
    with pytest.raises(MapFormatError, match="resolution_m"):
        save_probability_map(np.zeros((2, 2)), -1.0, (0.0, 0.0), tmp_path / "p.yaml")


# ---------------------------------------------------------------------------------- rasteriser
def test_builder_cell_centre_rule_and_border():
    b = MapBuilder(1.0, 1.0, 0.1)
    assert b.shape == (10, 10) and b.occupied.all()
    b.clear_rect(0.2, 0.2, 0.5, 0.5)  # centres 0.25, 0.35, 0.45
    free = ~b.occupied
    assert free.sum() == 9 and free[2:5, 2:5].all()
    b.fill_rect(0.3, 0.3, 0.4, 0.4)
    assert b.occupied[3, 3] and (~b.occupied).sum() == 8
    b.clear_rect(-5, -5, 5, 5)
    assert not b.occupied.any()
    m = b.build("t")
    assert m.name == "t" and m.occupied[0].all() and m.occupied[-1].all() and m.occupied[:, 0].all()
    assert (~m.occupied).sum() == 64
    with pytest.raises(ConfigError):
        b.fill_rect(1.0, 0.0, 0.0, 1.0)


def test_builder_shapes_areas():
    res = 0.02
    b = MapBuilder(10.0, 10.0, res, origin_xy_m=(-5.0, -5.0))
    b.circle((0.3, -0.2), 2.0, clear=True)
    assert abs((~b.occupied).sum() * res**2 - math.pi * 4.0) < 0.05
    b = MapBuilder(10.0, 10.0, res, origin_xy_m=(-5.0, -5.0))
    b.polygon([(-4, -4), (4, -4), (0, 4)], clear=True)
    assert abs((~b.occupied).sum() * res**2 - 32.0) < 0.1
    b.polygon([(-1, -3), (1, -3), (1, -1), (-1, -1)])  # square hole back
    assert abs((~b.occupied).sum() * res**2 - 28.0) < 0.1
    b = MapBuilder(10.0, 10.0, res, origin_xy_m=(-5.0, -5.0))
    b.wall((-3, -3), (3, 3), 0.4, clear=True)  # square caps: (6√2 + 0.4) × 0.4 (±1 diagonal of cells)
    assert abs((~b.occupied).sum() * res**2 - (6 * math.sqrt(2) + 0.4) * 0.4) < 8.9 * res / math.sqrt(2)
    b = MapBuilder(10.0, 10.0, res, origin_xy_m=(-5.0, -5.0))
    b.polyline([(-3, 0), (3, 0)], 1.0)  # round caps: 6 × 1 + π 0.5²
    assert abs((~b.occupied).sum() * res**2 - (6.0 + math.pi * 0.25)) < 0.05
    a1, a2 = MapBuilder(4, 4, 0.05), MapBuilder(4, 4, 0.05)
    a1.oriented_rect((1, 1), (1, 3), 0.5, 1.5, -0.3, 0.7, clear=True)  # heading +y: left = -x
    a2.clear_rect(0.3, 1.5, 1.3, 2.5)
    assert np.array_equal(a1.occupied, a2.occupied)


def test_route_helpers():
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    assert polyline_length(square, True) == 40.0 and polyline_length(square, False) == 30.0
    r = 2.0
    s = sample_route(square, True, r, 0.01)
    length = np.hypot(*np.diff(np.vstack([s, s[:1]]), axis=0).T).sum()
    assert abs(length - (40.0 - 8 * r + 2 * math.pi * r)) < 1e-3
    assert np.hypot(*np.diff(s, axis=0).T).max() <= 0.0101
    assert np.isclose(np.hypot(*(s - [r, r]).T).min(), r)  # corner arc centred at (2, 2)
    open_s = sample_route(square, False, r, 0.05)
    assert np.allclose(open_s[0], square[0]) and np.allclose(open_s[-1], square[-1])
    # clearance on a known map: a 4 m wide free strip around y = 0
    b = MapBuilder(20.0, 10.0, 0.05, origin_xy_m=(-10.0, -5.0))
    b.clear_rect(-9.0, -2.0, 9.0, 2.0)
    m = b.build()
    c = route_clearance_m(m, np.array([[-5.0, 0.0], [5.0, 0.0]]), False)
    assert 2.0 - 0.05 <= c <= 2.0
    assert route_clearance_m(m, np.array([[-5.0, 0.0], [50.0, 0.0]]), False) == 0.0


# ---------------------------------------------------------------------------------- built-in maps
def test_builtin_registry():
    assert BUILTIN_MAPS == ("lab", "corridor", "office")
    assert builtin_map("lab") is builtin_map("lab")
    with pytest.raises(ConfigError) as exc:
        builtin_map("moon")
    assert "'moon'" in str(exc.value) and all(n in str(exc.value) for n in BUILTIN_MAPS)
    with pytest.raises(ConfigError, match="default"):
        builtin_route("lab", "scenic")
    r, _ = builtin_route("lab")
    r[:] = 0.0
    assert builtin_route("lab")[0].any()  # a fresh copy each call
    assert builtin_routes("office") == ("default", "west", "east")


@pytest.mark.parametrize("name", BUILTIN_MAPS)
def test_builtin_maps_build_fast(name):
    t0 = time.perf_counter()
    m = builtin_map.__wrapped__(name)
    assert time.perf_counter() - t0 < 0.5
    assert np.array_equal(m.occupied, builtin_map(name).occupied)  # deterministic


@pytest.mark.parametrize("name", BUILTIN_MAPS)
def test_builtin_maps_are_closed_worlds(name):
    m = builtin_map(name)
    assert m.resolution_m == 0.05 and m.name == name and m.unknown is None
    assert m.occupied[0].all() and m.occupied[-1].all() and m.occupied[:, 0].all() and m.occupied[:, -1].all()
    free = (~m.blocked).mean()
    assert 0.3 < free < 0.9


ROUTES = [(n, r) for n in BUILTIN_MAPS for r in builtin_routes(n)]


@pytest.mark.parametrize("name, route", ROUTES)
def test_builtin_routes_have_clearance(name, route):
    m = builtin_map(name)
    pts, closed = builtin_route(name, route)
    assert pts.dtype == float and pts.ndim == 2 and pts.shape[1] == 2
    assert not np.array_equal(pts[0], pts[-1])
    assert not m.is_blocked(pts).any()
    assert route_clearance_m(m, pts, closed) >= CLEARANCE_M
    assert route_clearance_m(m, pts, closed, fillet_radius_m=FILLET_M) >= CLEARANCE_M
    # exact restatement on cell centres: nothing blocked within 1.5 m of the filleted route
    from scipy.spatial import cKDTree
    rows, cols = np.nonzero(m.blocked)
    d, _ = cKDTree(m.cell_center(rows, cols)).query(sample_route(pts, closed, FILLET_M, 0.05))
    assert d.min() > CLEARANCE_M
    widths = perpendicular_width_m(m, pts, closed)
    assert widths.min() >= 3.0


def test_lab_route_properties():
    m = builtin_map("lab")
    pts, closed = builtin_route("lab")
    assert closed
    length = polyline_length(pts, closed)
    assert 60.0 <= length <= 80.0
    assert np.hypot(*(pts[1] - pts[0])) >= 8.0
    a, b = route_edges(pts, closed)
    assert (np.isclose(a[:, 0], b[:, 0]) | np.isclose(a[:, 1], b[:, 1])).all()  # rectilinear
    assert np.hypot(*(b - a).T).min() >= 2 * FILLET_M  # every corner can take a 2 m fillet
    widths = perpendicular_width_m(m, pts, closed)
    assert np.median(widths) >= 3.9  # 4 m corridors; features take at most 0.4 m per wall
    assert m.extent_m == (0.0, 34.0, 0.0, 27.0)


def test_corridor_and_office_routes():
    pts, closed = builtin_route("corridor")
    assert not closed and polyline_length(pts, closed) >= 45.0
    for r in builtin_routes("office"):
        pts, closed = builtin_route("office", r)
        assert closed and polyline_length(pts, closed) >= 40.0 and np.hypot(*(pts[1] - pts[0])) >= 8.0


def test_lab_places_do_not_look_alike():
    """Coarse (0.2 m, like the SLAM grid) 8 m patches in the heading frame along the route: any two
    places at least 1 m apart differ in most of their blocked cells (Jaccard similarity < 0.6)."""
    m = builtin_map("lab")
    pts, closed = builtin_route("lab")
    k, half = 4, 20
    h, w = (m.shape[0] // k) * k, (m.shape[1] // k) * k
    coarse = m.blocked[:h, :w].reshape(h // k, k, w // k, k).any(axis=(1, 3))
    patches, where = [], []
    a, b = route_edges(pts, closed)
    for p, q in zip(a, b, strict=True):
        length = float(np.hypot(*(q - p)))
        d = (q - p) / length
        quarter = {(1, 0): 0, (0, 1): 1, (-1, 0): 2, (0, -1): 3}[tuple(np.round(d).astype(int))]
        for s in np.arange(0.0, length, 0.5):
            x, y = p + d * s
            i, j = int(y / 0.2), int(x / 0.2)
            if half <= i <= coarse.shape[0] - half and half <= j <= coarse.shape[1] - half:
                patches.append(np.rot90(coarse[i - half:i + half, j - half:j + half], -quarter).ravel())
                where.append((x, y))
    pm = np.array(patches, dtype=float)
    pos = np.array(where)
    inter = pm @ pm.T
    n = pm.sum(axis=1)
    jac = inter / (n[:, None] + n[None, :] - inter)
    apart = np.hypot(*(pos[:, None] - pos[None]).transpose(2, 0, 1)) >= 1.0
    assert len(patches) > 100
    assert jac[apart].max() < 0.6


# ---------------------------------------------------------------------------------- procedural
def test_procedural_is_deterministic_and_seed_dependent():
    m1, r1, c1 = generate_map(np.random.default_rng(7))
    m2, r2, c2 = generate_map(np.random.default_rng(7))
    m3, r3, _ = generate_map(np.random.default_rng(8))
    assert c1 and c2
    assert np.array_equal(m1.occupied, m2.occupied) and np.array_equal(r1, r2)
    assert not np.array_equal(m1.occupied, m3.occupied)


def test_procedural_uses_only_the_given_generator():
    np.random.seed(1234)
    before = np.random.get_state()[1].copy()
    generate_map(np.random.default_rng(0))
    assert np.array_equal(np.random.get_state()[1], before)
    with pytest.raises(ConfigError, match="Generator"):
        generate_map(np.random.RandomState(0))  # type: ignore[arg-type]


@pytest.mark.parametrize("seed", range(20))
def test_procedural_route_clearance(seed):
    t0 = time.perf_counter()
    m, pts, closed = generate_map(np.random.default_rng(seed))
    assert time.perf_counter() - t0 < 1.5
    assert closed and m.extent_m == (0.0, 30.0, 0.0, 22.0) and m.resolution_m == 0.05
    assert polyline_length(pts, closed) >= 40.0
    assert np.hypot(*(pts[1] - pts[0])) >= 10.0
    a, b = route_edges(pts, closed)
    assert (np.isclose(a[:, 0], b[:, 0]) | np.isclose(a[:, 1], b[:, 1])).all()
    signed_area = 0.5 * np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1])
    assert signed_area > 0  # counter-clockwise
    assert not np.array_equal(pts[0], pts[-1])
    assert route_clearance_m(m, pts, closed) >= CLEARANCE_M
    assert route_clearance_m(m, pts, closed, fillet_radius_m=FILLET_M) >= CLEARANCE_M
    assert perpendicular_width_m(m, pts, closed).min() >= 3.0
    assert m.occupied[0].all() and m.occupied[-1].all() and m.occupied[:, 0].all() and m.occupied[:, -1].all()


def test_procedural_parameters():
    m, pts, _ = generate_map(np.random.default_rng(1), FloorPlan(size_m=(40.0, 30.0), corridor_width_m=(4.0, 4.0),
                                                             resolution_m=0.1), name="big")
    assert m.name == "big" and m.extent_m == (0.0, 40.0, 0.0, 30.0) and m.resolution_m == 0.1
    assert route_clearance_m(m, pts, True, fillet_radius_m=FILLET_M) >= CLEARANCE_M
    with pytest.raises(ConfigError, match="FloorPlan.corridor_width_m"):
        FloorPlan(corridor_width_m=(2.5, 3.0))
    with pytest.raises(ConfigError, match="FloorPlan.corridor_width_m"):
        FloorPlan(corridor_width_m=(4.5, 3.5))
    with pytest.raises(ConfigError, match="FloorPlan.size_m must be a \\(width, height\\) pair, got 30.0"):
        FloorPlan(size_m=30.0)
    with pytest.raises(ConfigError, match="FloorPlan.furniture_per_100m2 must be >= 0, got -1"):
        FloorPlan(furniture_per_100m2=-1)
    with pytest.raises(ConfigError, match="generate_map.plan must be a FloorPlan"):
        generate_map(np.random.default_rng(0), {"size_m": (40.0, 30.0)})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="max_attempts"):
        generate_map(np.random.default_rng(0), FloorPlan(size_m=(8.0, 8.0), max_attempts=5))


def test_distance_transform_is_scipys_bit_for_bit():
    from scipy import ndimage

    from platoon_env.maps.distance import distance_to_blocked_cells

    rng = np.random.default_rng(11)
    for _ in range(400):
        shape = (int(rng.integers(1, 45)), int(rng.integers(1, 45)))
        blocked = rng.random(shape) < rng.choice([0.01, 0.1, 0.5, 1.0])
        if not blocked.any():
            blocked[int(rng.integers(shape[0])), int(rng.integers(shape[1]))] = True
        np.testing.assert_array_equal(distance_to_blocked_cells(blocked), ndimage.distance_transform_edt(~blocked))
    procedural = generate_map(np.random.default_rng(2))[0].blocked
    np.testing.assert_array_equal(distance_to_blocked_cells(procedural), ndimage.distance_transform_edt(~procedural))
    with pytest.raises(ValueError, match="blocked must be a 2-D grid with a blocked cell, got shape \\(3, 4\\) with 0"):
        distance_to_blocked_cells(np.zeros((3, 4), dtype=bool))
