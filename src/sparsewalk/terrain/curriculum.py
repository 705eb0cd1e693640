"""Terrain curricula: which tile (type, level) every env walks on after each reset."""

from __future__ import annotations

import torch

from sparsewalk.config import NUM_LEVELS, CurriculumConfig
from sparsewalk.terrain.world import TerrainPool

SPARSE_TYPES = ("stepping_stones_low", "stepping_stones_high", "balance_beams", "stepping_beams")
ADVANCED_TYPES = ("stepping_stones_high", "balance_beams", "stepping_beams")
"""Where the progressive curriculum sends sparse-class envs with probability p_prog."""
FAIL_DECAY = 0.995
"""Per-update decay of the advanced types' failure counts (``adaptive_types``): a memory of ~200 env steps."""
CELL_DECAY = 0.999
"""Per-update decay of the revisited cells' failure counts (``revisit_focus``): a memory of ~1,000 env steps."""
TILE_DECAY = 0.9999
"""Per-update decay of the tiles' failure counts (``tile_focus``): a memory of ~10,000 env steps, since a tile
gets a small share of a cell's episodes."""
RECENT_LEVELS = 64
"""``arrival_level='peers'``: how many of the latest ended episodes per tile type an arrival draws its level from."""


def p_prog(iteration: float, cfg: CurriculumConfig) -> float:
    """clip(p_max (T - T_start) / (T_end - T_start), 0, p_max)."""
    p = cfg.p_max * (iteration - cfg.progress_start) / (cfg.progress_end - cfg.progress_start)
    return float(min(max(p, 0.0), cfg.p_max))


class TerrainCurriculum:
    """Per-env terrain class, type and level.

    mode 'mixed': envs are split by ``class_weights`` into sparse, gaps and flat classes (fixed per env);
    sparse-class envs draw their type at every reset (progressive curriculum). Otherwise ``mode`` is one tile
    type for every env. ``fixed_level`` >= 0 pins every env to that level.
    """

    def __init__(self, cfg: CurriculumConfig, pool: TerrainPool, num_envs: int, mode: str, fixed_level: int,
                 gen: torch.Generator) -> None:
        self.cfg, self.pool, self.gen = cfg, pool, gen
        self.mode, self.fixed_level = mode, fixed_level
        self.iteration = 0
        t = {name: i for i, name in enumerate(pool.types)}
        self.type_ids = t
        n = num_envs
        if mode == "mixed":
            w = torch.tensor(cfg.class_weights, dtype=torch.float64)
            counts = torch.floor(w / w.sum() * n).long()
            counts[0] += n - counts.sum()
            self.env_class = torch.repeat_interleave(torch.arange(3), counts)  # 0 sparse, 1 gaps, 2 flat
        else:
            self.env_class = torch.full((n,), -1, dtype=torch.long)
        self.type = torch.zeros(n, dtype=torch.long)
        if fixed_level >= 0:
            self.level = torch.full((n,), fixed_level, dtype=torch.long)
        else:
            self.level = torch.randint(0, cfg.max_init_level + 1, (n,), generator=gen)
        self.levels = self.level[:, None].repeat(1, len(pool.types))
        """(N, types): the level each env has reached on each tile type; ``level`` is that of its current type.
        An env sent to another type at a reset continues there at its own level for that type, not at the level
        it reached elsewhere."""
        # cell lookup: (types, levels, variants) -> pool index
        V = max(len(ids) for per_level in pool.cell.values() for ids in per_level.values())
        self.variants = V
        table = torch.full((len(pool.types), NUM_LEVELS, V), -1, dtype=torch.long)
        for name, per_level in pool.cell.items():
            for lv, ids in per_level.items():
                table[t[name], lv, : len(ids)] = torch.tensor(ids)
        self.table = table
        self.adv_ids = torch.tensor([t[name] for name in ADVANCED_TYPES]) if mode == "mixed" else None
        self.fails = torch.ones(len(ADVANCED_TYPES), dtype=torch.float64)
        self.ended = torch.ones(len(ADVANCED_TYPES), dtype=torch.float64)
        """Decayed counts of the advanced types' ended episodes that moved down a level, and of all of them
        (one of each to start: the first draws are uniform)."""
        self.revisit = torch.zeros(n, dtype=torch.bool)
        """Envs whose episode plays an easier level than ``level`` (``cfg.revisit``): it does not move the level."""
        self.played = self.level.clone()
        """The level each env's episode plays: ``level``, or an easier one for a revisit."""
        self.cell_fails = torch.ones(len(pool.types), NUM_LEVELS, dtype=torch.float64)
        self.cell_ended = torch.ones(len(pool.types), NUM_LEVELS, dtype=torch.float64)
        """Decayed counts of the revisits of each (type, level) that failed (fell short of half the commanded
        distance and of half the track), and of all of them (one of each to start: the first draws are uniform);
        ``revisit_focus`` draws by their ratio."""
        self.recent = torch.full((len(pool.types), RECENT_LEVELS), -1, dtype=torch.long)
        """(types, K): the levels that the latest K episodes on each type that moved the curriculum left their env
        at (after its promotion or demotion), a ring; -1 where empty. ``arrival_level='peers'`` draws from it."""
        self.recent_next = torch.zeros(len(pool.types), dtype=torch.long)
        P = int(table.max()) + 1
        cell_of = (table >= 0).nonzero()  # (P, 3): the (type, level, variant) of every tile in the lookup
        self.tile_type = torch.full((P,), -1, dtype=torch.long)
        self.tile_level = torch.full((P,), -1, dtype=torch.long)
        """(P,): the type and the level of each pool tile (the inverse of ``table``)."""
        self.tile_type[table[table >= 0]], self.tile_level[table[table >= 0]] = cell_of[:, 0], cell_of[:, 1]
        self.pinned: torch.Tensor | None = None
        """(N,) pool indices: every episode of env i plays tile ``pinned[i]`` (:meth:`pin`), or None."""
        self.tile = torch.full((n,), -1, dtype=torch.long)
        """The pool index of the tile each env's episode plays (-1 before its first draw)."""
        self.tile_fails = torch.ones(P, dtype=torch.float64)
        self.tile_ended = torch.full((P,), 2.0, dtype=torch.float64)
        """Decayed counts of each tile's ended episodes that failed (covered less than half the commanded
        distance), and of all of them; one failure in two episodes to start, so that an unseen tile is drawn as
        often as a failing one. ``tile_focus`` draws a cell's variants by their ratio."""

    def set_iteration(self, iteration: int) -> None:
        self.iteration = iteration

    def update_levels(self, ids: torch.Tensor, distance: torch.Tensor, commanded: torch.Tensor,
                      track_length: torch.Tensor, miss: torch.Tensor | None = None) -> None:
        """Promote envs that walked more than half the track, demote those that covered less than half the
        commanded distance; envs promoted past the last level restart at a random level (Rudin et al.).
        ``miss`` (soft terrain, NaN elsewhere): the share of touchdowns over pits, which must also be small to
        move up, and moves down when large, since nothing falls there."""
        if self.fixed_level >= 0 or not self.cfg.level_curriculum:
            return
        up = distance > track_length / 2
        down = distance < commanded * 0.5
        if miss is not None:
            soft = ~torch.isnan(miss)
            up &= ~soft | (miss <= self.cfg.soft_promote_miss)
            down |= soft & (miss > self.cfg.soft_demote_miss)
        down &= ~up
        if self.cfg.tile_focus > 0:  # how each tile went (soft episodes play no tile)
            real = self.tile[ids] >= 0
            if miss is not None:
                real &= torch.isnan(miss)
            self.tile_fails *= TILE_DECAY
            self.tile_ended *= TILE_DECAY
            self.tile_fails.index_add_(0, self.tile[ids[real]], down[real].double())
            self.tile_ended.index_add_(0, self.tile[ids[real]], torch.ones(int(real.sum()), dtype=torch.float64))
        back = self.revisit[ids]
        if self.cfg.revisit_focus > 0:  # how each revisited cell went
            cell = self.type[ids[back]] * NUM_LEVELS + self.played[ids[back]]
            self.cell_fails *= CELL_DECAY
            self.cell_ended *= CELL_DECAY
            self.cell_fails.view(-1).index_add_(0, cell, down[back].double())
            self.cell_ended.view(-1).index_add_(0, cell, torch.ones(len(cell), dtype=torch.float64))
        keep = ~back  # an episode on an easier level says nothing about the env's own level
        ids, up, down = ids[keep], up[keep], down[keep]
        if len(ids) == 0:
            return
        if self.adv_ids is not None:
            on = self.type[ids][:, None] == self.adv_ids[None]  # (k, 3)
            self.fails = FAIL_DECAY * self.fails + (on & down[:, None]).sum(0)
            self.ended = FAIL_DECAY * self.ended + on.sum(0)
        lv = self.level[ids] + up.long() - down.long()
        top = lv >= NUM_LEVELS
        lv = torch.where(top, torch.randint(0, NUM_LEVELS, lv.shape, generator=self.gen), lv)
        self.level[ids] = lv.clamp(0, NUM_LEVELS - 1)
        if self.cfg.arrival_level == "peers":
            self._remember(self.type[ids], self.level[ids])

    def _remember(self, types: torch.Tensor, levels: torch.Tensor) -> None:
        """Push the levels that ended episodes left their envs at into each type's ring of recent levels."""
        K = self.recent.shape[1]
        for t in types.unique().tolist():
            v = levels[types == t][-K:]
            slots = (self.recent_next[t] + torch.arange(len(v))) % K
            self.recent[t, slots] = v
            self.recent_next[t] = (self.recent_next[t] + len(v)) % K

    def sample_types(self, ids: torch.Tensor) -> None:
        t = self.type_ids
        if self.mode != "mixed":
            self.type[ids] = t[self.mode]
            return
        cls = self.env_class[ids]
        k = len(ids)
        sparse = torch.full((k,), t["stepping_stones_low"])
        if self.cfg.progressive:
            if self.cfg.adaptive_types > 0:
                pick = torch.multinomial(self.advanced_weights(), k, replacement=True, generator=self.gen)
            else:  # the paper's uniform draw (and the same random stream as before the option)
                pick = torch.randint(0, 3, (k,), generator=self.gen)
            adv = self.adv_ids[pick]
            go = torch.rand(k, generator=self.gen) < p_prog(self.iteration, self.cfg)
            sparse = torch.where(go, adv, sparse)
        else:
            sparse = torch.tensor([t[n] for n in SPARSE_TYPES])[torch.randint(0, 4, (k,), generator=self.gen)]
        out = torch.where(cls == 0, sparse, torch.where(cls == 1, torch.full_like(sparse, t["gaps"]),
                                                         torch.full_like(sparse, t["flat"])))
        self.type[ids] = out

    def failure_rates(self) -> torch.Tensor:
        """(3,): the share of each advanced type's recent ended episodes that moved down a level."""
        return self.fails / self.ended.clamp(min=1e-9)

    def advanced_weights(self) -> torch.Tensor:
        """(3,): the probabilities of the advanced types in a progressive draw (``adaptive_types``)."""
        a, f = self.cfg.adaptive_types, self.failure_rates()
        share = f / f.sum() if f.sum() > 0 else torch.full_like(f, 1 / len(f))
        return (1 - a) / len(f) + a * share

    def pin(self, tiles: torch.Tensor) -> None:
        """Every episode of env i plays pool tile ``tiles[i]`` from now on (a batched eval of many cells)."""
        self.pinned = tiles.clone()

    def sample_tiles(self, ids: torch.Tensor) -> torch.Tensor:
        """Draw types (and a random variant) for ``ids``; returns their pool indices."""
        if self.pinned is not None:
            tiles = self.pinned[ids]
            self.type[ids], self.level[ids] = self.tile_type[tiles], self.tile_level[tiles]
            self.played[ids], self.tile[ids] = self.level[ids], tiles
            return tiles
        self.levels[ids, self.type[ids]] = self.level[ids]
        before = self.type[ids].clone()
        self.sample_types(ids)
        self.level[ids] = self.levels[ids, self.type[ids]]
        if self.cfg.arrival_level == "peers" and self.mode == "mixed":
            self._join_peers(ids, self.type[ids] != before)
        v = torch.randint(0, self.variants, (len(ids),), generator=self.gen)
        play = self.level[ids]
        if self.cfg.revisit > 0 and self.fixed_level < 0 and self.cfg.level_curriculum:
            # drawn only when on: the random stream of other runs is unchanged
            easier = (torch.rand(len(ids), generator=self.gen) * play).long()  # uniform in 0..level-1
            back = (torch.rand(len(ids), generator=self.gen) < self.cfg.revisit) & (play > 0)
            if self.cfg.revisit_focus > 0 and back.any():
                easier[back] = self._focused_levels(self.type[ids[back]], play[back])
            play = torch.where(back, easier, play)
            self.revisit[ids] = back
        self.played[ids] = play
        if self.cfg.tile_focus > 0:  # drawn only when on: the random stream of other runs is unchanged
            v = self._focused_variants(self.type[ids], play)
        tiles = self.table[self.type[ids], play, v]
        self.tile[ids] = tiles
        return tiles

    def tile_failure_rates(self) -> torch.Tensor:
        """(P,): the share of each tile's recent episodes that failed (``tile_focus``)."""
        return self.tile_fails / self.tile_ended.clamp(min=1e-9)

    def _focused_variants(self, types: torch.Tensor, levels: torch.Tensor) -> torch.Tensor:
        """A variant of each (type, level) cell: (1 - F) uniform, F by its tiles' failure rates."""
        cells = self.table[types, levels]  # (k, V) pool indices, -1 where a cell has fewer tiles
        have = cells >= 0
        uniform = have.double() / have.sum(-1, keepdim=True).double()
        f = torch.where(have, self.tile_failure_rates()[cells.clamp(min=0)], torch.zeros_like(uniform))
        total = f.sum(-1, keepdim=True)
        share = torch.where(total > 0, f / total.clamp(min=1e-12), uniform)
        a = self.cfg.tile_focus
        return torch.multinomial((1 - a) * uniform + a * share, 1, generator=self.gen).squeeze(-1)

    def cell_failure_rates(self) -> torch.Tensor:
        """(types, levels): the share of each cell's recent revisits that failed (``revisit_focus``)."""
        return self.cell_fails / self.cell_ended.clamp(min=1e-9)

    def _focused_levels(self, types: torch.Tensor, levels: torch.Tensor) -> torch.Tensor:
        """A level below each of ``levels`` on its type: (1 - F) uniform, F by the cells' failure rates."""
        below = torch.arange(NUM_LEVELS)[None, :] < levels[:, None]  # (k, levels)
        uniform = below.double() / levels[:, None].double()
        f = self.cell_failure_rates()[types] * below
        total = f.sum(-1, keepdim=True)
        share = torch.where(total > 0, f / total.clamp(min=1e-12), uniform)
        a = self.cfg.revisit_focus
        return torch.multinomial((1 - a) * uniform + a * share, 1, generator=self.gen).squeeze(-1)

    def _join_peers(self, ids: torch.Tensor, moved: torch.Tensor) -> None:
        """Envs ``ids[moved]`` arrive on another type: each takes the level that one of the latest episodes on
        that type (drawn at random) left its env at, after its promotion or demotion; an env keeps its own level
        while its type has no such episode yet."""
        new = ids[moved]
        for t in self.type[new].unique().tolist():
            seen = self.recent[t][self.recent[t] >= 0]
            if len(seen) == 0:
                continue
            mine = new[self.type[new] == t]
            pick = seen[torch.randint(0, len(seen), (len(mine),), generator=self.gen)]
            self.level[mine] = pick
            self.levels[mine, t] = pick

    def level_stats(self) -> dict[str, float]:
        """Mean level of the envs on each sparse tile type (and overall), for the logs."""
        out = {"terrain/level_mean": self.level.float().mean().item()}
        for name, t in self.type_ids.items():
            m = self.type == t
            if m.any() and name != "flat":
                out[f"terrain/level_{name}"] = self.level[m].float().mean().item()
        if self.cfg.revisit_focus > 0:  # the easier cell each type's revisits fail most on, and how often
            rates = self.cell_failure_rates()
            for name, t in self.type_ids.items():
                if name != "flat":
                    worst = int(rates[t].argmax())
                    out[f"terrain/revisit_worst_level_{name}"] = float(worst)
                    out[f"terrain/revisit_worst_fail_{name}"] = float(rates[t, worst])
        if self.cfg.tile_focus > 0:  # per type: the share of its tiles that fail more often than not
            rates = self.tile_failure_rates()
            for name, t in self.type_ids.items():
                if name != "flat":
                    out[f"terrain/tiles_failing_{name}"] = (rates[self.tile_type == t] > 0.5).double().mean().item()
        if self.adv_ids is not None and self.cfg.progressive:
            for name, f, w in zip(ADVANCED_TYPES, self.failure_rates().tolist(), self.advanced_weights().tolist()):
                out[f"terrain/fail_{name}"] = f
                if self.cfg.adaptive_types > 0:
                    out[f"terrain/draw_{name}"] = w
        return out

    def state_dict(self) -> dict:
        return {"type": self.type.clone(), "level": self.level.clone(), "levels": self.levels.clone(),
                "iteration": self.iteration, "fails": self.fails.clone(), "ended": self.ended.clone(),
                "revisit": self.revisit.clone(), "recent": self.recent.clone(), "recent_next": self.recent_next.clone(),
                "played": self.played.clone(), "cell_fails": self.cell_fails.clone(), "cell_ended": self.cell_ended.clone(),
                "tile": self.tile.clone(), "tile_fails": self.tile_fails.clone(), "tile_ended": self.tile_ended.clone()}

    def load_state_dict(self, st: dict) -> None:
        self.type, self.level, self.iteration = st["type"].clone(), st["level"].clone(), st["iteration"]
        # a checkpoint from before the per-type levels: every type starts at the env's one level
        self.levels = st["levels"].clone() if "levels" in st else self.level[:, None].repeat(1, len(self.pool.types))
        if "fails" in st:  # older checkpoints: the counts start afresh (uniform)
            self.fails, self.ended = st["fails"].clone(), st["ended"].clone()
        self.revisit = st["revisit"].clone() if "revisit" in st else torch.zeros_like(self.level, dtype=torch.bool)
        if "recent" in st:
            self.recent, self.recent_next = st["recent"].clone(), st["recent_next"].clone()
        else:  # older checkpoints: the rings start empty (arrivals keep their own level until they fill)
            self.recent.fill_(-1)
            self.recent_next.zero_()
        if "played" in st:
            self.played = st["played"].clone()
            self.cell_fails, self.cell_ended = st["cell_fails"].clone(), st["cell_ended"].clone()
        else:  # older checkpoints: the episodes under way play the env's level; the cells' counts start afresh
            self.played = self.level.clone()
            self.cell_fails.fill_(1.0)
            self.cell_ended.fill_(1.0)
        if "tile_fails" in st and st["tile_fails"].shape == self.tile_fails.shape:
            self.tile = st["tile"].clone()
            self.tile_fails, self.tile_ended = st["tile_fails"].clone(), st["tile_ended"].clone()
        else:  # older checkpoints, or a pool of another size: the tiles' counts start afresh, and the
            # episodes under way (which the caller resets) count for no tile
            self.tile.fill_(-1)
            self.tile_fails.fill_(1.0)
            self.tile_ended.fill_(2.0)
