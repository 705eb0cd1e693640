"""Terrain generators, edge masks, heightmaps, the tile pool and the curricula."""

import dataclasses

import numpy as np
import pytest
import torch

from sparsewalk.config import NUM_LEVELS, TERRAIN_TYPES, ConfigError, CurriculumConfig, TerrainConfig
from sparsewalk.sensors.heightmap import BODY_SHAPE, HeightSampler
from sparsewalk.terrain import generate
from sparsewalk.terrain.curriculum import TerrainCurriculum, p_prog
from sparsewalk.terrain.edges import (DROP_THRESHOLD, EdgeMaskError, EdgeTable, codes_from_distance,
                                      distance_to_edges, tile_edges)
from sparsewalk.terrain.generators import lerp
from sparsewalk.terrain.layout import rasterize

CFG = TerrainConfig()
ALL = [(t, lv) for t in TERRAIN_TYPES for lv in range(NUM_LEVELS)]


def _overlap_area(a, b):
    ix = min(a[0] + a[3] / 2, b[0] + b[3] / 2) - max(a[0] - a[3] / 2, b[0] - b[3] / 2)
    iy = min(a[1] + a[4] / 2, b[1] + b[4] / 2) - max(a[1] - a[4] / 2, b[1] - b[4] / 2)
    return max(ix, 0) * max(iy, 0)


@pytest.mark.parametrize("type_,level", ALL)
def test_tile_invariants(type_, level):
    t = generate(type_, level, CFG, np.random.default_rng(level))
    b = t.boxes
    # sizes and the track: start platform, >= 6 m of sparse track, goal platform
    assert t.sparse_start == CFG.start_length and t.sparse_length >= 6.0 - 1e-9
    assert t.length >= t.sparse_end + CFG.goal_length - 1e-9
    assert t.heights.shape == (round(t.width / t.resolution), round(t.length / t.resolution))
    assert CFG.pit_depth[0] <= t.pit_depth <= CFG.pit_depth[1]
    # boxes within the tile
    assert np.all(b[:, 0] - b[:, 3] / 2 >= -1e-9) and np.all(b[:, 0] + b[:, 3] / 2 <= t.length + 1e-9)
    assert np.all(np.abs(b[:, 1]) + b[:, 4] / 2 <= t.width / 2 + 1e-9)
    assert np.all(np.abs(b[:, 2]) <= max(CFG.height_variation) + 1e-9) and np.allclose(b[:, 5], -t.pit_depth)
    # no two boxes overlap (they may touch)
    for i in range(len(b)):
        for j in range(i + 1, len(b)):
            assert _overlap_area(b[i], b[j]) < 1e-9, (i, j)
    # platforms at height 0 on the spawn and goal
    assert t.height_at(np.array([t.spawn[0]]), np.array([t.spawn[1]]))[0] == 0.0
    assert t.height_at(np.array([t.sparse_end + 0.5]), np.array([0.0]))[0] == 0.0
    assert 0.0 <= t.sparsity() < 1.0


@pytest.mark.parametrize("level", [0, 4, 9])
def test_specified_sizes(level):
    d = level / 9
    rng = np.random.default_rng(0)
    stones = generate("stepping_stones_high", level, CFG, rng)
    sizes = stones.boxes[stones.boxes[:, 4] < CFG.tile_width - 1e-9][:, 3]
    np.testing.assert_allclose(sizes, lerp(CFG.stone_size, d))
    assert stones.params["gap_x"] == pytest.approx(lerp(CFG.stone_gap_x, d))
    assert stones.params["gap_y"] == pytest.approx(lerp(CFG.stone_gap_y, d))
    assert stones.params["stone_jitter"] == pytest.approx(lerp(CFG.stone_jitter, d))
    low = generate("stepping_stones_low", level, CFG, rng)
    assert low.params["stone_jitter"] == pytest.approx(lerp(CFG.stone_jitter, d) * CFG.low_randomness_scale)
    beams = generate("balance_beams", level, CFG, rng)
    narrow = beams.boxes[beams.boxes[:, 4] < CFG.tile_width - 1e-9]
    np.testing.assert_allclose(narrow[:, 4], lerp(CFG.beam_width, d))
    steps = generate("stepping_beams", level, CFG, rng)
    sb = steps.boxes[steps.boxes[:, 4] < CFG.tile_width - 1e-9]
    np.testing.assert_allclose(sb[:, 3], lerp(CFG.stepping_beam_length, d))
    xs = np.unique(sb[:, 0].round(6))
    pitch = lerp(CFG.stepping_beam_length, d) + lerp(CFG.stepping_beam_gap, d)
    nominal = CFG.start_length + (np.arange(len(xs)) + 0.5) * pitch
    # each beam shifted along x by at most row_jitter x gap (Fig. 5's maximum randomisation), never overlapping
    shift = lerp(CFG.row_jitter, d) * lerp(CFG.stepping_beam_gap, d)
    assert np.all(np.abs(xs - nominal) <= shift + 1e-6)
    assert np.all(np.diff(xs) > lerp(CFG.stepping_beam_length, d))
    assert (level == 0) == np.allclose(xs, nominal)
    gaps = generate("gaps", level, CFG, rng)
    xs = np.sort(np.concatenate([gaps.boxes[:, 0] - gaps.boxes[:, 3] / 2, gaps.boxes[:, 0] + gaps.boxes[:, 3] / 2]))
    widths = xs[2::2] - xs[1:-1:2]
    np.testing.assert_allclose(widths, lerp(CFG.gap_width, d))


def test_hardest_levels_match_the_paper():
    beams = generate("balance_beams", 9, CFG, np.random.default_rng(0))
    assert beams.params["stone_width"] == pytest.approx(0.175) and beams.params["row_offset"] == 0.0
    steps = generate("stepping_beams", 9, CFG, np.random.default_rng(0))
    assert steps.params["beam_length"] == pytest.approx(0.15) and steps.params["gap"] == pytest.approx(0.275)
    assert steps.params["row_spacing"] == 0.0
    assert beams.params["continuous"] and len(beams.boxes) == 3  # one beam between the two platforms
    assert steps.params["beam_jitter"] == pytest.approx(0.48)
    gaps = generate("gaps", 9, CFG, np.random.default_rng(0))
    assert gaps.params["gap_width"] == pytest.approx(0.7)


def test_sparsity_of_the_hardest_stones_without_randomisation_is_76_3_percent():
    cfg = dataclasses.replace(CFG, stone_jitter=(0.0, 0.0), row_jitter=(0.0, 0.0))
    t = generate("stepping_stones_high", 9, cfg, np.random.default_rng(0))
    assert t.sparsity() == pytest.approx(1 - 0.2**2 / (0.45 * 0.375))
    assert round(t.sparsity() * 100, 1) == 76.3


@pytest.mark.parametrize("type_", TERRAIN_TYPES)
def test_same_seed_same_tile(type_):
    a = generate(type_, 6, CFG, np.random.default_rng(7))
    b = generate(type_, 6, CFG, np.random.default_rng(7))
    c = generate(type_, 6, CFG, np.random.default_rng(8))
    np.testing.assert_array_equal(a.boxes, b.boxes)
    np.testing.assert_array_equal(a.heights, b.heights)
    if type_ != "flat":
        assert not np.array_equal(a.boxes, c.boxes)


def test_bad_terrain_input_names_the_allowed_values():
    with pytest.raises(ConfigError, match="unknown terrain type 'lava'.*stepping_stones"):
        generate("lava", 0, CFG, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="invalid terrain level 10.*0-9"):
        generate("gaps", 10, CFG, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="stone_jitter"):
        TerrainConfig(stone_jitter=(0.0, 0.6))
    with pytest.raises(ConfigError, match="stone_size"):
        TerrainConfig(stone_size=(3.5, 0.2))
    with pytest.raises(ConfigError, match="height_variation.*>= 0"):
        TerrainConfig(height_variation=(-0.01, 0.05))


def test_height_variation_can_grow_over_the_levels():
    """A training-only terrain may start with level stone tops; a single number (older configs) is (h, h)."""
    cfg = TerrainConfig(height_variation=(0.0, 0.09))
    tops = {lv: generate("stepping_stones_low", lv, cfg, np.random.default_rng(0)).boxes[:-2, 2] for lv in (0, 3, 9)}
    assert np.all(tops[0] == 0.0)
    assert np.abs(tops[3]).max() <= 0.03 + 1e-9 < np.abs(tops[9]).max() <= 0.09 + 1e-9
    assert TerrainConfig(height_variation=0.05).height_variation == (0.05, 0.05) == CFG.height_variation


def test_beam_level_power_keeps_the_ends_and_spaces_the_levels_finer_at_the_hard_end():
    """A power p < 1 maps level L to Appendix B's difficulty (L / 9) ** p: levels 0 and 9 are Appendix B's own
    tiles, level 4 with p = 0.5 is Appendix B's difficulty 2 / 3 (level 6); other types are untouched."""
    ladder = TerrainConfig(beam_level_power=0.5)

    def params(cfg, level, type_="balance_beams"):
        return generate(type_, level, cfg, np.random.default_rng(3)).params

    for lv in (0, 9):
        assert params(ladder, lv) == params(CFG, lv)
    p4 = params(ladder, 4)
    assert p4["stone_width"] == pytest.approx(lerp(CFG.beam_width, 2 / 3))
    assert p4["row_offset"] == pytest.approx(lerp(CFG.beam_row_offset, 2 / 3))
    assert p4["pitch"] == pytest.approx(CFG.beam_stone_length + lerp(CFG.beam_stone_gap, 2 / 3))
    assert params(ladder, 4, "stepping_beams") == params(CFG, 4, "stepping_beams")
    with pytest.raises(ConfigError, match="beam_level_power"):
        TerrainConfig(beam_level_power=0.0)


def test_continuous_training_beams_replace_a_share_of_the_balance_beam_tiles():
    """``beam_continuous_share`` (training only): that share of the balance-beam tiles is one continuous beam of
    ``beam_continuous_width`` at the tile's difficulty; at 0 (every eval) no draw is made, so Appendix B's tiles
    are exactly as before."""
    def tile(cfg, level, seed=3):
        return generate("balance_beams", level, cfg, np.random.default_rng(seed))

    zero = tile(dataclasses.replace(CFG, beam_continuous_share=0.0), 4)
    np.testing.assert_array_equal(zero.boxes, tile(CFG, 4).boxes)
    every = dataclasses.replace(CFG, beam_continuous_share=1.0)
    for lv in (0, 4, 9):
        t = tile(every, lv)
        p = t.params
        assert p["continuous"] and p["row_offset"] == 0.0
        assert p["stone_width"] == pytest.approx(lerp(CFG.beam_continuous_width, lv / 9))
        beam = t.boxes[np.isclose(t.boxes[:, 4], p["stone_width"])]  # the one beam across the sparse part
        assert len(beam) == 1 and beam[0, 1] == pytest.approx(0.0) and beam[0, 3] >= CFG.sparse_length
    # a share in between: some tiles of a level are beams, the others Appendix B's rows
    half = dataclasses.replace(CFG, beam_continuous_share=0.5)
    kinds = {tile(half, 2, seed).params["continuous"] for seed in range(12)}
    assert kinds == {True, False}
    for bad in (-0.1, 1.5):
        with pytest.raises(ConfigError, match="beam_continuous_share"):
            TerrainConfig(beam_continuous_share=bad)
    with pytest.raises(ConfigError, match="beam_continuous_width"):
        TerrainConfig(beam_continuous_width=(0.6, 0.0))


def _step_grid():
    """A 1 m x 1 m grid at 1 cm: height 0.2 for x >= 0.5 m, 0 before."""
    h = np.zeros((100, 100), dtype=np.float32)
    h[:, 50:] = 0.2
    return h


def _box(x0, x1, y0, y1, top=0.0, bottom=-0.5):
    return [(x0 + x1) / 2, (y0 + y1) / 2, top, x1 - x0, y1 - y0, bottom]


def _codes(boxes, pts):
    edges = tile_edges(np.array(boxes))
    table = EdgeTable([edges], 2.0, 2.0, 0.02)
    xy = torch.tensor(pts, dtype=torch.float32)[None]
    tile = torch.zeros(1, dtype=torch.long)
    numba_codes = table.codes(tile, xy)[0].tolist()
    torch_codes = table.codes_torch(tile, xy)[0].tolist()
    ref = codes_from_distance(distance_to_edges(edges, xy[0, :, 0].numpy(), xy[0, :, 1].numpy())).tolist()
    assert numba_codes == torch_codes == ref
    return numba_codes


def test_edge_masks_of_a_hand_made_stone_are_exact():
    # a 0.2 m stone from x = 0.5 to 0.7, y = -0.1 to 0.1, over a pit
    stone = [_box(0.5, 0.7, -0.1, 0.1)]
    # distances to the nearest side: 2.4 mm inside the 2.5 cm line, 1 mm beyond it, the ring, the centre
    pts = [[0.5 + 0.0249, 0.0], [0.5 + 0.0251, 0.0], [0.5 + 0.0499, 0.0], [0.5 + 0.0501, 0.0], [0.6, 0.0],
           [0.6, 0.1 - 0.001], [0.5 - 0.02, 0.0], [0.5 - 0.03, 0.0],  # a foot centred 2 cm past the edge rests on it
           [0.5 + 0.03, -0.1 + 0.03]]  # a corner: 3 cm from both sides is the ring
    assert _codes(stone, pts) == [1, 2, 2, 0, 0, 1, 1, 0, 2]


def test_abutting_boxes_of_one_height_have_no_edge_between_them_and_a_step_down_has_one():
    flat = [_box(0.0, 0.5, -0.5, 0.5), _box(0.5, 1.0, -0.5, 0.5, top=0.01)]  # 1 cm step: one surface
    assert _codes(flat, [[0.49, 0.0], [0.51, 0.0]]) == [0, 0]
    step = [_box(0.0, 0.5, -0.5, 0.5), _box(0.5, 1.0, -0.5, 0.5, top=0.05)]  # 5 cm step down toward -x
    # the upper box's side is an edge; the lower box beside it has none there (the surface beside it rises)
    assert _codes(step, [[0.51, 0.0], [0.54, 0.0], [0.49, 0.0], [0.45, 0.0]]) == [1, 2, 0, 0]
    # a side that is only partly covered drops along the rest of it
    part = [_box(0.0, 0.5, -0.5, 0.5), _box(0.5, 1.0, 0.0, 0.5)]
    assert _codes(part, [[0.49, 0.3], [0.49, -0.3], [0.46, -0.3]]) == [0, 1, 2]


def test_a_degenerate_box_is_refused_with_the_tile_named():
    from sparsewalk.terrain.world import layout_edges

    t = generate("stepping_stones_low", 3, CFG, np.random.default_rng(0))
    bad = dataclasses.replace(t, boxes=np.concatenate([t.boxes, [[3.0, 0.0, 0.0, 0.0, 0.2, -0.5]]]))
    with pytest.raises(EdgeMaskError, match=r"stepping_stones_low level 3.*box \d+.*degenerate"):
        layout_edges(bad, 7)


def _fractions_from_sizes(layout):
    """Inner and ring fractions of the sparse tops, from the box sizes: every sparse box is a rectangle
    whose sides drop unless an abutting box of about its height covers them (then they do not, and for
    these tiles such a box covers the whole side)."""
    b = layout.boxes
    sparse = (b[:, 0] > layout.sparse_start) & (b[:, 0] < layout.sparse_end)
    d1, d2 = 0.025, 0.05
    inner = ring = area = 0.0
    for k in np.flatnonzero(sparse):
        cx, cy, top, sx, sy, _ = b[k]
        drop = []  # sides -x, +x, -y, +y
        for s, (line, lo, hi) in enumerate([(cx - sx / 2, cy - sy / 2, cy + sy / 2), (cx + sx / 2, cy - sy / 2, cy + sy / 2),
                                            (cy - sy / 2, cx - sx / 2, cx + sx / 2), (cy + sy / 2, cx - sx / 2, cx + sx / 2)]):
            covered = False
            for j in range(len(b)):
                if j == k or b[j, 2] < top - DROP_THRESHOLD:
                    continue
                jx0, jx1, jy0, jy1 = b[j, 0] - b[j, 3] / 2, b[j, 0] + b[j, 3] / 2, b[j, 1] - b[j, 4] / 2, b[j, 1] + b[j, 4] / 2
                if s < 2:
                    far = jx0 if s == 1 else jx1
                    covered |= abs(far - line) < 1e-6 and jy0 <= lo + 1e-6 and jy1 >= hi - 1e-6
                else:
                    far = jy0 if s == 3 else jy1
                    covered |= abs(far - line) < 1e-6 and jx0 <= lo + 1e-6 and jx1 >= hi - 1e-6
            drop.append(not covered)

        def kept(d):  # area farther than d from every dropping side
            w = sx - d * (drop[0] + drop[1])
            h = sy - d * (drop[2] + drop[3])
            return max(w, 0) * max(h, 0)

        a = sx * sy
        inner += a - kept(d1)
        ring += kept(d1) - kept(d2)
        area += a
    return inner / area, ring / area


@pytest.mark.parametrize("type_", [t for t in TERRAIN_TYPES if t != "flat"])
@pytest.mark.parametrize("level", [0, 5, 9])
def test_edge_fractions_match_the_box_sizes(type_, level):
    from sparsewalk.terrain.world import edge_fractions

    t = generate(type_, level, CFG, np.random.default_rng(level))
    if type_ == "balance_beams" and 0 < t.params["row_offset"] < t.params["stone_width"]:
        pytest.skip("staggered rows overlap: sides are partly covered, which the closed form does not model")
    got = edge_fractions(t)
    want = _fractions_from_sizes(t)
    assert got == pytest.approx(want, abs=0.005)
    if (type_, level) in (("stepping_stones_high", 9), ("stepping_stones_low", 9)):
        assert got == pytest.approx((0.4375, 0.3125), abs=0.02)  # the figures for 0.2 m stones


def test_staggered_beam_fractions_lie_between_the_closed_forms():
    from sparsewalk.terrain.world import edge_fractions

    t = generate("balance_beams", 5, CFG, np.random.default_rng(5))
    assert 0 < t.params["row_offset"] < t.params["stone_width"]
    inner, ring = edge_fractions(t)
    w, L = t.params["stone_width"], t.params["stone_length"]
    all_sides = 1 - (w - 0.05) * (L - 0.05) / (w * L)  # every side drops
    y_sides = 0.05 / w  # only the long sides drop
    assert y_sides - 0.01 < inner < all_sides + 0.01


def test_heightmaps_on_a_hand_made_step():
    h = torch.from_numpy(_step_grid())[None]
    sampler = HeightSampler(h, torch.tensor([-1.0]), res=0.01, width=1.0)
    tile = torch.zeros(1, dtype=torch.long)
    base = torch.tensor([[0.3, 0.0, 0.5]])  # 0.2 m before the step, base 0.5 m above the lower ground
    hb = sampler.body_map(tile, base, torch.zeros(1))
    assert hb.shape == (1, *BODY_SHAPE)
    xs = torch.linspace(-0.5, 1.1, 33)
    world_x = 0.3 + xs
    for i, x in enumerate(world_x.tolist()):
        expected = -1.5 if x < 0 else (-0.5 if x < 0.5 - 1e-6 else (-0.3 if x < 1.0 else -1.5))
        expected = max(expected, -1.5)
        if abs(x - 0.5) > 0.006 and abs(x - 1.0) > 0.006 and abs(x) > 0.006:
            assert torch.allclose(hb[0, i], torch.tensor(expected)), (x, hb[0, i, 0])
    # turned by 90 degrees the body x axis runs along world +y, parallel to the step: the centre line
    # (body y = 0, world x = 0.7) is on the upper side; body y = +0.4 maps to world x = 0.3, the lower side
    hb90 = sampler.body_map(tile, torch.tensor([[0.7, -0.45, 0.5]]), torch.tensor([np.pi / 2]))
    assert torch.allclose(hb90[0, 10:29, 8], torch.tensor(-0.3))
    assert torch.allclose(hb90[0, 10:29, 16], torch.tensor(-0.5))
    feet = torch.tensor([[[0.45, 0.0], [0.2, 0.0], [0.7, 0.0], [0.45, 0.3]]])
    hf = sampler.foot_maps(tile, base, torch.zeros(1), feet)
    assert hf.shape == (1, 4, 5, 5)
    assert torch.allclose(hf[0, 1], torch.tensor(-0.5)) and torch.allclose(hf[0, 2], torch.tensor(-0.3))
    # the foot 5 cm before the step sees the step in its front two rows
    torch.testing.assert_close(hf[0, 0, :, 0], torch.tensor([-0.5, -0.5, -0.5, -0.3, -0.3]))


def test_rasterize_takes_the_highest_box():
    boxes = np.array([[0.5, 0.0, 0.1, 1.0, 1.0, -1.0], [0.25, 0.0, 0.3, 0.2, 0.2, -1.0]])
    g = rasterize(boxes, 1.0, 1.0, 0.05, -1.0)
    assert g.max() == pytest.approx(0.3) and g.min() == pytest.approx(0.1)


class _FakePool:
    types = TERRAIN_TYPES

    def __init__(self):
        self.cell = {t: {lv: [i * 10 + lv] for lv in range(10)} for i, t in enumerate(TERRAIN_TYPES)}


def test_level_curriculum_promotes_and_demotes():
    cfg = CurriculumConfig(max_init_level=4)
    cur = TerrainCurriculum(cfg, _FakePool(), 4, "stepping_stones_low", -1, torch.Generator().manual_seed(0))
    cur.level[:] = torch.tensor([3, 3, 3, 9])
    ids = torch.arange(4)
    track = torch.full((4,), 6.0)
    distance = torch.tensor([3.5, 1.0, 2.0, 4.0])
    commanded = torch.tensor([10.0, 10.0, 3.0, 10.0])
    cur.update_levels(ids, distance, commanded, track)
    # walked > half the track: up; < half the commanded distance: down; otherwise unchanged;
    # promoted past level 9: a random level
    assert cur.level[:3].tolist() == [4, 2, 3]
    assert 0 <= cur.level[3] <= 9
    tiles = cur.sample_tiles(ids)
    assert tiles[:3].tolist() == [4, 2, 3]  # stepping_stones_low is type 0 in the fake pool
    fixed = TerrainCurriculum(cfg, _FakePool(), 2, "gaps", 7, torch.Generator().manual_seed(0))
    fixed.update_levels(torch.arange(2), torch.tensor([9.0, 0.0]), torch.tensor([0.0, 9.0]), torch.full((2,), 6.0))
    assert fixed.level.tolist() == [7, 7]


def test_each_type_keeps_its_own_level():
    from sparsewalk.terrain.curriculum import TerrainCurriculum

    class Pool:
        types = ("stepping_stones_low", "gaps")
        cell = {t: {lv: [2 * lv + i] for lv in range(NUM_LEVELS)} for i, t in enumerate(types)}

    cfg = CurriculumConfig()
    cur = TerrainCurriculum(cfg, Pool(), 2, "stepping_stones_low", -1, torch.Generator().manual_seed(0))
    ids = torch.arange(2)
    cur.sample_tiles(ids)
    cur.level[:] = 7  # reached level 7 on stones
    cur.mode = "gaps"
    cur.sample_tiles(ids)  # now sent to gaps: its gaps level is its first one, not 7
    assert cur.level.tolist() == cur.levels[:, 1].tolist() and (cur.level != 7).all()
    cur.level[:] = 2
    cur.mode = "stepping_stones_low"
    cur.sample_tiles(ids)  # back on stones at 7; gaps keeps 2
    assert cur.level.tolist() == [7, 7] and cur.levels[:, 1].tolist() == [2, 2]
    st = cur.state_dict()
    del st["levels"]  # a checkpoint from before
    cur.load_state_dict(st)
    assert cur.levels.tolist() == [[7, 7], [7, 7]]


def test_progressive_curriculum():
    cfg = CurriculumConfig(p_max=0.6, progress_start=100, progress_end=300, class_weights=(0.5, 0.25, 0.25))
    assert p_prog(0, cfg) == 0.0 and p_prog(100, cfg) == 0.0
    assert p_prog(200, cfg) == pytest.approx(0.3) and p_prog(1000, cfg) == pytest.approx(0.6)
    n = 4000
    cur = TerrainCurriculum(cfg, _FakePool(), n, "mixed", -1, torch.Generator().manual_seed(0))
    ids = torch.arange(n)
    t = {name: i for i, name in enumerate(TERRAIN_TYPES)}
    cur.sample_types(ids)
    sparse = cur.env_class == 0
    assert sparse.sum() == n // 2 and (cur.env_class == 1).sum() == n // 4
    assert torch.all(cur.type[sparse] == t["stepping_stones_low"])  # before T_start: lower-randomness stones
    assert torch.all(cur.type[cur.env_class == 1] == t["gaps"]) and torch.all(cur.type[cur.env_class == 2] == t["flat"])
    cur.set_iteration(1000)
    cur.sample_types(ids)
    moved = (cur.type[sparse] != t["stepping_stones_low"]).float().mean()
    assert abs(moved - 0.6) < 0.04
    adv = cur.type[sparse][cur.type[sparse] != t["stepping_stones_low"]]
    assert set(adv.tolist()) == {t["stepping_stones_high"], t["balance_beams"], t["stepping_beams"]}


def test_adaptive_types_send_more_envs_to_the_type_that_fails():
    n = 3000
    t = {name: i for i, name in enumerate(TERRAIN_TYPES)}
    cfg = CurriculumConfig(p_max=1.0, progress_start=0, progress_end=1, class_weights=(1.0, 0.0, 0.0),
                           adaptive_types=0.75)
    cur = TerrainCurriculum(cfg, _FakePool(), n, "mixed", -1, torch.Generator().manual_seed(0))
    cur.set_iteration(10)
    ids = torch.arange(n)
    cur.sample_types(ids)
    # no episode has ended yet: uniform over the three advanced types
    assert torch.allclose(cur.advanced_weights(), torch.full((3,), 1 / 3, dtype=torch.float64))
    for _ in range(50):  # balance-beam episodes move down a level, the others up
        beams = cur.type == t["balance_beams"]
        cur.level[:] = 5
        distance = torch.where(beams, torch.tensor(0.5), torch.tensor(5.0))
        cur.update_levels(ids, distance, torch.full((n,), 8.0), torch.full((n,), 6.0))
        cur.sample_types(ids)
    f = cur.failure_rates()
    assert f[1] > 0.9 and f[0] < 0.1 and f[2] < 0.1  # ADVANCED_TYPES order: stones high, balance, stepping beams
    w = cur.advanced_weights()
    assert w.sum().item() == pytest.approx(1.0) and w[1] > 0.75 and min(w[0], w[2]) >= 0.25 / 3
    share = (cur.type == t["balance_beams"]).float().mean()
    assert abs(share - w[1]) < 0.04  # the draws follow the weights
    stats = cur.level_stats()
    assert stats["terrain/fail_balance_beams"] == pytest.approx(f[1].item())
    assert stats["terrain/draw_balance_beams"] == pytest.approx(w[1].item())
    # resume: the counts travel with the curriculum's state
    other = TerrainCurriculum(cfg, _FakePool(), n, "mixed", -1, torch.Generator().manual_seed(1))
    other.load_state_dict(cur.state_dict())
    assert torch.equal(other.advanced_weights(), w)
    with pytest.raises(ConfigError, match="adaptive_types"):
        CurriculumConfig(adaptive_types=1.5)


def test_revisit_plays_easier_levels_without_moving_the_curriculum():
    n = 4000
    cfg = CurriculumConfig(revisit=0.25)
    cur = TerrainCurriculum(cfg, _FakePool(), n, "stepping_stones_low", -1, torch.Generator().manual_seed(0))
    cur.level[:] = torch.arange(n) % 10
    ids = torch.arange(n)
    played = cur.sample_tiles(ids) % 10  # _FakePool: tile index = 10 x type + level
    back = cur.revisit
    assert torch.equal(played[~back], cur.level[~back])  # the others play their own level
    assert torch.all(played[back] < cur.level[back])  # revisiting envs play an easier one
    assert not back[cur.level == 0].any()  # nothing below level 0
    assert abs(back[cur.level > 0].float().mean() - 0.25) < 0.03
    assert set(played[back & (cur.level == 9)].tolist()) == set(range(9))  # uniform over the easier levels
    # their outcome moves nothing; the others move as usual
    before = cur.level.clone()
    cur.update_levels(ids, torch.full((n,), 5.0), torch.full((n,), 8.0), torch.full((n,), 6.0))
    assert torch.equal(cur.level[back], before[back])
    up = ~back & (before < 9)
    assert torch.equal(cur.level[up], before[up] + 1)
    # resume: the flags travel with the state; a checkpoint from before the option has none
    other = TerrainCurriculum(cfg, _FakePool(), n, "stepping_stones_low", -1, torch.Generator().manual_seed(1))
    other.load_state_dict(cur.state_dict())
    assert torch.equal(other.revisit, back)
    st = cur.state_dict()
    del st["revisit"]
    other.load_state_dict(st)
    assert not other.revisit.any()
    # off (the default): every episode at the env's own level
    off = TerrainCurriculum(CurriculumConfig(), _FakePool(), n, "stepping_stones_low", -1,
                            torch.Generator().manual_seed(0))
    off.level[:] = torch.arange(n) % 10
    assert torch.equal(off.sample_tiles(ids) % 10, off.level) and not off.revisit.any()
    with pytest.raises(ConfigError, match="revisit"):
        CurriculumConfig(revisit=1.0)




def test_revisit_focus_sends_revisits_to_the_cells_that_fail():
    from sparsewalk.terrain.curriculum import CELL_DECAY

    n = 4000
    cfg = CurriculumConfig(revisit=0.5, revisit_focus=1.0)
    cur = TerrainCurriculum(cfg, _FakePool(), n, "stepping_stones_low", -1, torch.Generator().manual_seed(0))
    t = cur.type_ids["stepping_stones_low"]
    cur.level[:] = 9
    ids = torch.arange(n)
    # no revisit has ended yet: the draws are uniform
    played = cur.sample_tiles(ids) % 10
    back = cur.revisit.clone()
    assert set(played[back].tolist()) == set(range(9))
    # the revisits of level 2 fall (0.5 m of 8 commanded); those of the other levels cross (5 m of a 6 m track)
    fell = played == 2
    cur.update_levels(ids, torch.where(fell, 0.5, 5.0), torch.full((n,), 8.0), torch.full((n,), 6.0))
    rates = cur.cell_failure_rates()[t]
    assert rates[2] > 0.99 and torch.all(rates[[0, 1, 3, 4, 5, 6, 7, 8]] < 0.01)
    assert torch.equal(cur.level[back], torch.full((int(back.sum()),), 9))  # revisits moved no level
    stats = cur.level_stats()
    assert stats["terrain/revisit_worst_level_stepping_stones_low"] == 2.0
    assert stats["terrain/revisit_worst_fail_stepping_stones_low"] > 0.99
    assert abs(cur.cell_ended[t].sum() - (int(back.sum()) + 10 * CELL_DECAY)) < 1e-6  # each counted once
    # with F = 1, the revisits go by the failure rates: nearly all to level 2 (the others keep a trace of the
    # prior); with F = 0.5, half of them do, the rest spread uniformly
    focused = float(rates[2] / rates[:9].sum())
    assert focused > 0.95
    cur.level[:] = 9
    played = cur.sample_tiles(ids) % 10
    assert cur.revisit.sum() > 1000 and abs((played[cur.revisit] == 2).float().mean() - focused) < 0.02
    half = TerrainCurriculum(CurriculumConfig(revisit=0.5, revisit_focus=0.5), _FakePool(), n, "stepping_stones_low",
                             -1, torch.Generator().manual_seed(0))
    half.load_state_dict(cur.state_dict())
    half.level[:] = 9
    played = half.sample_tiles(ids) % 10
    share = (played[half.revisit] == 2).float().mean()
    assert abs(share - (0.5 / 9 + 0.5 * focused)) < 0.04
    # a level below the env's own only, and the counts survive a resume; older checkpoints start them afresh
    half.level[:] = 2
    played = half.sample_tiles(ids) % 10
    assert torch.all(played[half.revisit] < 2)
    other = TerrainCurriculum(cfg, _FakePool(), n, "stepping_stones_low", -1, torch.Generator().manual_seed(1))
    other.load_state_dict(cur.state_dict())
    assert torch.equal(other.cell_fails, cur.cell_fails) and torch.equal(other.played, cur.played)
    st = cur.state_dict()
    for k in ("played", "cell_fails", "cell_ended"):
        del st[k]
    other.load_state_dict(st)
    assert torch.all(other.cell_fails == 1) and torch.equal(other.played, other.level)
    with pytest.raises(ConfigError, match="revisit_focus"):
        CurriculumConfig(revisit_focus=1.5)

def test_tile_focus_sends_episodes_to_the_tiles_that_fail():
    from sparsewalk.terrain.curriculum import TILE_DECAY

    class Pool4:  # four variants per cell: tile index = 4 x (10 x type + level) + variant
        types = TERRAIN_TYPES
        cell = {t: {lv: [(i * 10 + lv) * 4 + v for v in range(4)] for lv in range(10)} for i, t in enumerate(TERRAIN_TYPES)}

    n = 4000
    cfg = CurriculumConfig(tile_focus=1.0)
    cur = TerrainCurriculum(cfg, Pool4(), n, "stepping_stones_low", -1, torch.Generator().manual_seed(0))
    cur.level[:] = 3
    ids = torch.arange(n)
    tiles = cur.sample_tiles(ids)
    assert torch.all(tiles // 4 == 3) and set((tiles % 4).tolist()) == {0, 1, 2, 3}  # no episode yet: uniform
    assert abs((tiles % 4 == 1).float().mean() - 0.25) < 0.03
    # the episodes on variant 1 fall (0.5 m of 8 commanded); those on the others cross (5 m of a 6 m track)
    fell = tiles % 4 == 1
    cur.update_levels(ids, torch.where(fell, 0.5, 5.0), torch.full((n,), 8.0), torch.full((n,), 6.0))
    rates = cur.tile_failure_rates()
    assert rates[13] > 0.99 and max(rates[12], rates[14], rates[15]) < 0.01
    assert rates[0] == 0.5  # an unseen tile keeps its prior: one failure in two
    assert abs(cur.tile_ended[12:16].sum() - (n + 8 * TILE_DECAY)) < 1e-6  # every episode counted once
    stats = cur.level_stats()
    assert stats["terrain/tiles_failing_stepping_stones_low"] == pytest.approx(1 / 40)  # rate > 0.5
    # with F = 1 nearly every episode of the cell plays variant 1; with F = 0.5, half of them do
    cur.level[:] = 3
    tiles = cur.sample_tiles(ids)
    focused = float(rates[13] / rates[12:16].sum())
    assert abs((tiles % 4 == 1).float().mean() - focused) < 0.02 and focused > 0.97
    half = TerrainCurriculum(CurriculumConfig(tile_focus=0.5), Pool4(), n, "stepping_stones_low", -1,
                             torch.Generator().manual_seed(0))
    half.load_state_dict(cur.state_dict())
    assert torch.equal(half.tile_fails, cur.tile_fails) and torch.equal(half.tile, cur.tile)
    half.level[:] = 3
    tiles = half.sample_tiles(ids)
    assert abs((tiles % 4 == 1).float().mean() - (0.5 / 4 + 0.5 * focused)) < 0.03
    # a pool of another size, or a checkpoint from before the option: the counts start afresh
    st = cur.state_dict()
    st["tile_fails"] = st["tile_fails"][:10]
    half.load_state_dict(st)
    assert torch.all(half.tile_fails == 1) and torch.all(half.tile == -1)
    for k in ("tile", "tile_fails", "tile_ended"):
        del st[k]
    half.load_state_dict(st)
    assert torch.all(half.tile_ended == 2)
    # off (the default): the same random stream as before the option
    a = TerrainCurriculum(CurriculumConfig(), Pool4(), n, "stepping_stones_low", -1, torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(0)
    torch.randint(0, CurriculumConfig().max_init_level + 1, (n,), generator=g)  # the initial levels' draw
    a.level[:] = 3
    assert torch.equal(a.sample_tiles(ids) % 4, torch.randint(0, 4, (n,), generator=g))
    with pytest.raises(ConfigError, match="tile_focus"):
        CurriculumConfig(tile_focus=-0.1)


def test_peers_arrival_joins_the_frontier_of_the_type():
    n = 2000
    cfg = CurriculumConfig(progressive=False, class_weights=(1.0, 0.0, 0.0), arrival_level="peers")
    cur = TerrainCurriculum(cfg, _FakePool(), n, "mixed", -1, torch.Generator().manual_seed(0))
    t = cur.type_ids
    sb = t["stepping_beams"]
    sparse = [t[name] for name in ("stepping_stones_low", "stepping_stones_high", "balance_beams", "stepping_beams")]
    cur.type[:] = torch.tensor(sparse)[torch.arange(n) % 4]
    cur.levels[:] = 1  # every env has played each type at level 1 ...
    cur.level[:] = 1
    on_beams = (cur.type == sb).nonzero().flatten()
    cur.level[on_beams] = 7 + torch.arange(len(on_beams)) % 2  # ... except those now on stepping beams: 7 or 8
    ids = torch.arange(0, n, 3)  # a third of the envs reset; the others stay where they are
    # before any episode has ended on a type, an arrival keeps its own level there
    first = TerrainCurriculum(cfg, _FakePool(), n, "mixed", -1, torch.Generator().manual_seed(0))
    first.type[:], first.level[:], first.levels[:] = cur.type, cur.level, cur.levels
    first.sample_tiles(ids)
    assert torch.all(first.level[ids][first.type[ids] != cur.type[ids]] == 1)
    # the stepping-beam envs among ids cross (up a level: 8 or 9) and the others fall (down to 0)
    ended = ids
    crossed = cur.type[ended] == sb
    cur.update_levels(ended, torch.where(crossed, 5.0, 0.5), torch.full((len(ended),), 8.0),
                      torch.full((len(ended),), 6.0))
    assert set(cur.recent[sb][cur.recent[sb] >= 0].tolist()) == {8, 9}
    assert set(cur.recent[t["balance_beams"]][cur.recent[t["balance_beams"]] >= 0].tolist()) == {0}
    before_type, before_level = cur.type.clone(), cur.level.clone()
    played = cur.sample_tiles(ids) % 10  # _FakePool: tile index = 10 x type + level
    moved = cur.type[ids] != before_type[ids]
    to_beams = moved & (cur.type[ids] == sb)
    assert to_beams.sum() > 50
    assert set(cur.level[ids[to_beams]].tolist()) == {8, 9}  # where the latest beam episodes left their envs
    assert torch.equal(played, cur.level[ids])
    assert torch.equal(cur.levels[ids[to_beams], sb], cur.level[ids[to_beams]])
    assert torch.equal(cur.level[ids[~moved]], before_level[ids[~moved]])  # no move: the env's own level
    to_others = moved & (cur.type[ids] != sb)
    assert torch.all(cur.level[ids[to_others]] == 0)  # the latest episodes there fell
    # the rings travel with the state; a checkpoint from before them starts them empty
    other = TerrainCurriculum(cfg, _FakePool(), n, "mixed", -1, torch.Generator().manual_seed(1))
    other.load_state_dict(cur.state_dict())
    assert torch.equal(other.recent, cur.recent) and torch.equal(other.recent_next, cur.recent_next)
    st = cur.state_dict()
    del st["recent"], st["recent_next"]
    fresh = TerrainCurriculum(cfg, _FakePool(), n, "mixed", -1, torch.Generator().manual_seed(1))
    fresh.load_state_dict(st)
    assert torch.all(fresh.recent == -1)
    # a ring keeps the latest RECENT_LEVELS levels
    from sparsewalk.terrain.curriculum import RECENT_LEVELS

    cur._remember(torch.full((RECENT_LEVELS + 5,), sb), torch.arange(RECENT_LEVELS + 5) % 10)
    assert sorted(cur.recent[sb].tolist()) == sorted((torch.arange(5, RECENT_LEVELS + 5) % 10).tolist())
    # 'own' (the default): an arrival continues at the level it had on that type, and no ring is kept
    own = TerrainCurriculum(CurriculumConfig(progressive=False, class_weights=(1.0, 0.0, 0.0)), _FakePool(), n,
                            "mixed", -1, torch.Generator().manual_seed(0))
    own.type[:], own.level[:], own.levels[:] = before_type, before_level, 1
    own.levels[:, sb] = 9  # the level every env reached on stepping beams when it last played them
    own.update_levels(ids, torch.full((len(ids),), 0.5), torch.full((len(ids),), 8.0), torch.full((len(ids),), 6.0))
    assert torch.all(own.recent == -1)
    own.sample_tiles(ids)
    arrivals = ids[own.type[ids] != before_type[ids]]
    assert torch.equal(own.level[arrivals], torch.where(own.type[arrivals] == sb, 9, 1))
    with pytest.raises(ConfigError, match="arrival_level"):
        CurriculumConfig(arrival_level="best")


def test_fused_heightmap_kernel_matches_the_torch_path():
    from sparsewalk.sensors import heightmap as hm

    if hm._numba is None:
        pytest.skip("numba not installed")
    rng = np.random.default_rng(0)
    layouts = [generate(t, 5, CFG, rng) for t in ("stepping_stones_high", "balance_beams", "gaps")]
    H = max(lt.heights.shape[0] for lt in layouts)
    W = max(lt.heights.shape[1] for lt in layouts)
    grids = np.stack([np.pad(lt.heights, ((0, H - lt.heights.shape[0]), (0, W - lt.heights.shape[1])),
                             constant_values=-lt.pit_depth) for lt in layouts])
    floor = torch.tensor([-lt.pit_depth for lt in layouts], dtype=torch.float32)
    s = HeightSampler(torch.from_numpy(grids), floor, CFG.resolution, CFG.tile_width)
    n = 64
    tile = torch.from_numpy(rng.integers(0, 3, n))
    base = torch.from_numpy(np.c_[rng.uniform(-0.5, 10, n), rng.uniform(-1.8, 1.8, n),
                                  rng.uniform(0.1, 0.4, n)].astype(np.float32))
    yaw = torch.from_numpy(rng.uniform(-3, 3, n).astype(np.float32))
    feet = base[:, None, :2] + torch.from_numpy(rng.normal(size=(n, 4, 2)).astype(np.float32) * 0.2)
    fused = s.maps(tile, base, yaw, feet)
    ref = torch.cat([s.body_map(tile, base, yaw).reshape(n, -1), s.foot_maps(tile, base, yaw, feet).reshape(n, -1)], -1)
    assert fused.shape == ref.shape == (n, 661)
    # float32 (torch) and float64 (numba) rounding may put a point that sits exactly on a cell border into
    # the neighbouring cell; everything else is identical
    assert ((fused - ref).abs() > 1e-6).float().mean() < 1e-3


def _beams_over_two_pits(seed: int, **sampler_kw):
    """The same level-0 balance beams over a 0.3 m pit (tile 0) and a 0.7 m one (tile 1): (exact sampler, sampler
    with ``sampler_kw``, base, yaw, feet) for 32 robots at random poses over the beams."""
    rng = np.random.default_rng(seed)
    shallow, deep = (dataclasses.replace(CFG, pit_depth=(d, d)) for d in (0.3, 0.7))
    a, b = (generate("balance_beams", 0, c, np.random.default_rng(5)) for c in (shallow, deep))
    grids = torch.from_numpy(np.stack([a.heights, b.heights]))
    floor = torch.tensor([-0.3, -0.7])
    n = 32
    base = torch.from_numpy(np.c_[rng.uniform(1.5, 7.0, n), rng.uniform(-0.2, 0.2, n),
                                  rng.uniform(0.15, 0.3, n)].astype(np.float32))
    yaw = torch.from_numpy(rng.uniform(-0.3, 0.3, n).astype(np.float32))
    feet = base[:, None, :2] + torch.from_numpy(rng.normal(size=(n, 4, 2)).astype(np.float32) * 0.15)
    return (HeightSampler(grids, floor, CFG.resolution, CFG.tile_width),
            HeightSampler(grids, floor, CFG.resolution, CFG.tile_width, **sampler_kw), base, yaw, feet)


def test_a_raised_map_floor_shows_every_pit_at_one_depth():
    """``env.obs.heightmap_floor``: values below it read the floor (both map paths), the others are untouched, and
    the env's sampler takes it from the config."""
    from sparsewalk.config import get_preset
    from sparsewalk.env.env import LocomotionEnv
    from sparsewalk.sensors import heightmap as hm

    default, raised, base, yaw, feet = _beams_over_two_pits(1, clip=(-0.42, 1.0))
    n = base.shape[0]
    for tile in (torch.zeros(n, dtype=torch.long), torch.ones(n, dtype=torch.long)):
        full, low = default.maps(tile, base, yaw, feet), raised.maps(tile, base, yaw, feet)
        torch.testing.assert_close(low, full.clamp(min=-0.42))
        ref = torch.cat([raised.body_map(tile, base, yaw).reshape(n, -1),
                         raised.foot_maps(tile, base, yaw, feet).reshape(n, -1)], -1)
        assert ((low - ref).abs() > 1e-6).float().mean() < 1e-3
        assert (full < -0.42).any() and (low >= -0.42).all()
    # the same beams over a 0.3 m and a 0.7 m pit give the same maps
    torch.testing.assert_close(raised.maps(torch.zeros(n, dtype=torch.long), base, yaw, feet),
                               raised.maps(torch.ones(n, dtype=torch.long), base, yaw, feet))
    assert hm.HEIGHT_CLIP == (-1.5, 1.0) and default.clip == hm.HEIGHT_CLIP
    cfg = get_preset("hmap_gt")
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, num_envs=2, terrain="balance_beams",
                                                           obs=dataclasses.replace(cfg.env.obs, heightmap_floor=-0.42)))
    env = LocomotionEnv(cfg, seed=0)
    try:
        assert env.sampler.clip == (-0.42, 1.0)
        maps = env.reset()["critic"][:, -661:]
        assert maps.min() >= -0.42 - 1e-6
    finally:
        env.close()
    with pytest.raises(ConfigError, match="heightmap_floor"):
        dataclasses.replace(cfg.env.obs, heightmap_floor=0.2)


def test_a_pit_value_shows_every_pit_at_one_deep_looking_depth():
    """``env.obs.heightmap_pit_value``: below the floor every value reads the pit value (both map paths), values
    at or above the floor are the exact ones, a 0.3 m and a 0.7 m pit read the same, and the env takes it from the
    config."""
    from sparsewalk.config import get_preset
    from sparsewalk.env.env import LocomotionEnv

    exact, snap, base, yaw, feet = _beams_over_two_pits(2, clip=(-0.42, 1.0), pit_value=-1.0)
    n = base.shape[0]
    for tile in (torch.zeros(n, dtype=torch.long), torch.ones(n, dtype=torch.long)):
        full, view = exact.maps(tile, base, yaw, feet), snap.maps(tile, base, yaw, feet)
        pit = full < -0.42
        assert pit.any() and (~pit).any()
        assert (view[pit] == -1.0).all()
        torch.testing.assert_close(view[~pit], full[~pit])
        ref = torch.cat([snap.body_map(tile, base, yaw).reshape(n, -1),
                         snap.foot_maps(tile, base, yaw, feet).reshape(n, -1)], -1)
        assert ((view - ref).abs() > 1e-6).float().mean() < 1e-3
    torch.testing.assert_close(snap.maps(torch.zeros(n, dtype=torch.long), base, yaw, feet),
                               snap.maps(torch.ones(n, dtype=torch.long), base, yaw, feet))
    cfg = get_preset("hmap_gt")
    obs = dataclasses.replace(cfg.env.obs, heightmap_floor=-0.42, heightmap_pit_value=-1.0)
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, num_envs=2, terrain="balance_beams", obs=obs))
    env = LocomotionEnv(cfg, seed=0)
    try:
        assert env.sampler.clip == (-0.42, 1.0) and env.sampler.pit_value == -1.0
        maps = env.reset()["critic"][:, -661:]
        assert ((maps >= -0.42 - 1e-6) | (maps == -1.0)).all()
    finally:
        env.close()
    with pytest.raises(ConfigError, match="heightmap_pit_value.*< heightmap_floor"):
        dataclasses.replace(obs, heightmap_pit_value=-0.3)


def test_heightmap_shift_moves_the_actors_maps_by_one_cell_and_leaves_the_critics_exact():
    """``env.obs.heightmap_shift`` p: a share p of the envs' actor maps moved by one cell (H^b and each H^f alike,
    the border repeating); the critic's maps stay exact; p = 0 gives the exact maps."""
    from sparsewalk.config import get_preset
    from sparsewalk.env import LocomotionEnv
    from sparsewalk.sensors.heightmap import shift_maps

    b = torch.arange(33 * 17, dtype=torch.float32).view(1, 33, 17)
    f = 1000 + torch.arange(100, dtype=torch.float32).view(1, 4, 5, 5)
    maps = torch.cat([b.reshape(1, -1), f.reshape(1, -1)], -1).repeat(4, 1)
    out = shift_maps(maps, torch.tensor([0, 1, 2, 3]))
    ob, of = out[:, :561].view(4, 33, 17), out[:, 561:].view(4, 4, 5, 5)
    assert torch.equal(ob[0, :32], b[0, 1:]) and torch.equal(ob[0, 32], b[0, 32])  # ahead; the far row repeats
    assert torch.equal(ob[1, 1:], b[0, :32]) and torch.equal(ob[1, 0], b[0, 0])
    assert torch.equal(ob[2, :, :16], b[0, :, 1:]) and torch.equal(ob[3, :, 1:], b[0, :, :16])
    assert torch.equal(of[0, :, :4], f[0, :, 1:]) and torch.equal(of[3, :, :, 1:], f[0, :, :, :4])
    cfg = get_preset("hmap_gt")
    for p in (1.0, 0.0):
        obs = dataclasses.replace(cfg.env.obs, heightmap_shift=p)
        c = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, num_envs=4, terrain="stepping_stones_low",
                                                              obs=obs))
        env = LocomotionEnv(c, seed=0)
        try:
            o = env.step(torch.zeros(4, 12)).obs
            actor, exact = o["policy"][:, -661:], o["critic"][:, -661:]
            torch.testing.assert_close(exact, env.heightmaps)
            if p == 0:
                assert torch.equal(actor, exact)
                continue
            shifts = torch.stack([shift_maps(exact, torch.full((4,), d)) for d in range(4)])  # (4 dirs, N, 661)
            assert all(any(torch.equal(actor[i], shifts[d, i]) for d in range(4)) for i in range(4))
            assert not torch.equal(actor, exact)
        finally:
            env.close()
    from sparsewalk.eval.crossing import crossing_config

    shifted = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, obs=dataclasses.replace(
        cfg.env.obs, heightmap_shift=0.3)))
    assert crossing_config(shifted, "gaps", 2, 4, 1, 0.8).env.obs.heightmap_shift == 0.0  # evals: the exact maps
    with pytest.raises(ConfigError, match="heightmap_shift"):
        dataclasses.replace(cfg.env.obs, heightmap_shift=1.5)


def test_every_tile_model_shares_one_mjdata_layout():
    """The CPU backend steps every tile (and soft terrain's flat model) with one MjData per thread: their layouts
    must match, which the padding boxes' collision bit keeps (MuJoCo 4.2's rollout refuses a mismatch)."""
    import mujoco

    from sparsewalk.config import get_preset
    from sparsewalk.terrain.world import TerrainPool

    cfg = get_preset("hmap_gt")
    pool = TerrainPool(TERRAIN_TYPES, cfg.env.terrain_cfg, cfg.sim, 1, 0, (0, 9))
    models = list(pool.models) + [pool.soft_model(cfg.sim)]
    assert len({(m.nbvh, m.nbvhstatic, m.nbuffer, m.ngeom) for m in models}) == 1
    # and the padding still never collides: no robot or tile geom has the padding's bit in its conaffinity
    from sparsewalk.terrain.world import PADDING_CONTYPE

    m = models[0]
    pad = np.array([mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)])
    assert (m.geom_conaffinity & PADDING_CONTYPE == 0).all() and (m.geom_contype[np.char.startswith(pad, "tile_box")]
                                                                   == PADDING_CONTYPE).any()
