"""The paper's networks (Section II, Fig. 2-3, Table 5): terrain reconstructor, I-E estimator, actor-critic.

Reading of Table 5. Its CNN lists are {channels, kernels, strides, paddings}, and the kernel, stride and
padding lists are one entry longer than the channel list. We read the extra entry as a max-pool right after
the first convolution (it has no channels of its own), the same way in both CNNs:
- depth encoder: conv(2->32, k7, s4, p3), ELU, max-pool(k7, s4, p3), conv(32->64, k3, s2, p1), ELU,
  conv(64->64, k3, s2, p1), ELU; a 2 x 58 x 87 input gives 64 x 1 x 2 = 128 features;
- map encoder: conv(1->32, k7, s2, p3), ELU, max-pool(k3, s1, p1), conv(32->64, k3, s2, p1), ELU; a 33 x 17
  map gives 64 x 9 x 5 = 45 tokens of 64 values, one per local zone of the map.
SA {[256, 256], 64, 1}: tokens of 64 values, one attention head, then an MLP [256, 256] on the fused vector.
We fuse the proprioception token (z^prop projected to 64) with the 45 map tokens in one self-attention layer
(pre-norm, residual), pool [prop token, mean of map tokens] and apply the MLP and the final linear layer L.

The U-Net refine decoder (the paper's Fig. 8 is not available) is ours: 33 x 17 -> a 3 x 3 conv at C
channels, a stride-2 conv to 2C at 17 x 9, a 3 x 3 conv at 2C, a transposed conv back to 33 x 17, a skip
concatenation and a 3 x 3 conv at C, and a 1 x 1 conv predicting a residual that is added to the rough map.
C = ``ModelConfig.unet_channels``, 4 by default: on the 2-core CPU host, forward + backward of 1536 maps took
0.95 s with two convs per level at C = 8, 0.56 s with one conv at C = 8 and 0.29 s with one conv at C = 4
(small convolutions are inefficient on CPU, and this block runs for every step of every replayed sequence).
All convolutional blocks keep their weights and activations channels-last, which oneDNN runs about 1.8x
faster here (map encoder forward + backward at batch 1536: 583 ms -> 317 ms).
"""

from __future__ import annotations

import torch
from torch import nn

from sparsewalk.algo.actor_critic import mlp
from sparsewalk.config import ModelConfig
from sparsewalk.env.observations import PROPRIO_DIM
from sparsewalk.sensors.heightmap import BODY_SHAPE, FOOT_SHAPE

HB = BODY_SHAPE[0] * BODY_SHAPE[1]
"""561 values of H^b (33 x 17)."""
HF = 4 * FOOT_SHAPE[0] * FOOT_SHAPE[1]
"""100 values of H^f (4 feet x 5 x 5)."""
HIDDEN = 128
"""GRU width of both recurrent encoders (Table 5: GRU {1, 128})."""
TOKEN = 64
POS_GAIN = 30.0
"""The map tokens' position embedding is stored divided by this (an equalised learning rate): Adam moves every
weight by about the learning rate per step, and an embedding that starts at zero beside tokens of about 0.15
would take thousands of steps to matter. Measured offline from a student trained without it (docs/model.md)."""


def conv_out(n: int, k: int, s: int, p: int) -> int:
    return (n + 2 * p - k) // s + 1


DEPTH_CNNS = {
    # (out channels or 0 for a max-pool, kernel, stride, padding) per layer, ELU after each convolution
    "paper": ((32, 7, 4, 3), (0, 7, 4, 3), (64, 3, 2, 1), (64, 3, 2, 1)),
    "mid": ((32, 7, 4, 3), (64, 3, 2, 1), (64, 3, 2, 1), (64, 3, 2, 1)),
    "fine": ((32, 5, 2, 2), (64, 3, 2, 1), (64, 3, 2, 1), (64, 3, 2, 1)),
}
"""The depth CNNs ``ModelConfig.depth_cnn`` names. 'paper': Table 5 as the module doc reads it (a 7 x 7 convolution
of stride 4, then a stride-4 max-pool: 58 x 87 is 4 x 6 after the first two layers; 128 features). 'mid': the
max-pool replaced by a learned stride-2 convolution (64 x 2 x 3 = 384 features). 'fine': four stride-2
convolutions, the first 5 x 5 (64 x 4 x 6 = 1536 features). Ours, from an offline probe in which CNNs without the
early stride-4 max-pool mapped one depth pair to the seen cells of H^b 2-3 cm better than Table 5's layers; inside a
whole T-RCr trained offline 'fine' was no better (docs/model.md, "Session 37", "Session 38"). The GRU's input weights
take any feature width."""


class DepthCNN(nn.Module):
    """(B, 2, H, W) depth frames -> (B, out_dim) features; ``kind`` is a key of :data:`DEPTH_CNNS`."""

    def __init__(self, frames: int = 2, height: int = 58, width: int = 87, kind: str = "paper") -> None:
        super().__init__()
        if kind not in DEPTH_CNNS:
            raise ValueError(f"unknown depth CNN {kind!r}: one of {sorted(DEPTH_CNNS)}")
        layers: list[nn.Module] = []
        h, w, c = height, width, frames
        for out, k, s, p in DEPTH_CNNS[kind]:
            if out == 0:
                # the max-pool before the ELU of the convolution ahead of it: ELU is increasing, so
                # max-pool(ELU(x)) = ELU(max-pool(x)), and the ELU then runs on 1/14 of the values
                layers.insert(len(layers) - 1, nn.MaxPool2d(k, s, p))
            else:
                layers += [nn.Conv2d(c, out, k, s, p), nn.ELU(inplace=True)]
                c = out
            h, w = conv_out(h, k, s, p), conv_out(w, k, s, p)
        self.net = nn.Sequential(*layers, nn.Flatten())
        self.out_dim = c * h * w
        self.to(memory_format=torch.channels_last)

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        return self.net(depth.contiguous(memory_format=torch.channels_last))


class UNetRefine(nn.Module):
    """(B, 33, 17) rough map -> (B, 33, 17) refined map (a residual on the rough map)."""

    def __init__(self, channels: int = 8) -> None:
        super().__init__()
        c = channels

        def block(i: int, o: int) -> nn.Sequential:
            return nn.Sequential(nn.Conv2d(i, o, 3, 1, 1), nn.ELU(inplace=True))

        self.enc = block(1, c)
        self.down = nn.Sequential(nn.Conv2d(c, 2 * c, 3, 2, 1), nn.ELU(inplace=True))
        self.mid = block(2 * c, 2 * c)
        self.up = nn.ConvTranspose2d(2 * c, c, 3, 2, 1)
        self.dec = block(2 * c, c)
        self.head = nn.Conv2d(c, 1, 1)
        self.to(memory_format=torch.channels_last)

    def forward(self, rough: torch.Tensor) -> torch.Tensor:
        x = rough[:, None].contiguous(memory_format=torch.channels_last)
        e = self.enc(x)
        m = self.mid(self.down(e))
        u = self.up(m, output_size=e.shape[-2:])
        return rough + self.head(self.dec(torch.cat([u, e], 1)))[:, 0]


class Recurrent(nn.Module):
    """One GRU step (1 layer) or, for the w/o-GRU ablation, an MLP of the same width with no memory.

    forward(x (B, in), h (B, 128)) -> (y (B, 128), h' (B, 128)); the MLP returns h' = y and ignores h."""

    def __init__(self, in_dim: int, gru: bool = True) -> None:
        super().__init__()
        self.gru = gru
        self.cell = (nn.GRUCell(in_dim, HIDDEN) if gru
                     else nn.Sequential(nn.Linear(in_dim, HIDDEN), nn.ELU(inplace=True)))

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        y = self.cell(x, h) if self.gru else self.cell(x)
        return y, y


class TerrainReconstructor(nn.Module):
    """T-RCr: z^depth = GRU([MLP(z^prop), CNN(d)]), H^rough = MLP(z^depth), H^refined = UNet(H^rough).

    forward(depth (B, 2, H, W), z_prop (B, 128), h (B, 128)) -> rough (B, 33, 17), refined (B, 33, 17),
    h' (B, 128). ``depth_features`` may pass CNN(d) computed beforehand (frames repeat between 10 Hz
    updates)."""

    def __init__(self, cfg: ModelConfig, frames: int, height: int, width: int) -> None:
        super().__init__()
        self.use_prop, self.use_refine = cfg.trcr_proprio, cfg.refine
        self.cnn = DepthCNN(frames, height, width, cfg.depth_cnn)
        self.prop_mlp = mlp(HIDDEN, (64,), 64) if self.use_prop else None
        self.memory = Recurrent(self.cnn.out_dim + (64 if self.use_prop else 0), cfg.trcr_memory == "gru")
        self.rough = mlp(HIDDEN, (128, 256), HB)
        self.refine = UNetRefine(cfg.unet_channels) if self.use_refine else None

    def encode(self, features: torch.Tensor, z_prop: torch.Tensor, h: torch.Tensor):
        """One step of the memory: CNN(d) features (B, F) and z^prop (B, 128) -> (z^depth (B, 128), h')."""
        if self.use_prop:
            features = torch.cat([nn.functional.elu(self.prop_mlp(z_prop), inplace=True), features], -1)
        return self.memory(features, h)

    def decode(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z^depth (B, 128) -> (H^rough, H^refined) (B, 33, 17); no state, so any batch of steps at once."""
        rough = self.rough(z).view(-1, *BODY_SHAPE)
        return rough, self.refine(rough) if self.use_refine else rough

    def forward(self, depth: torch.Tensor, z_prop: torch.Tensor, h: torch.Tensor,
                depth_features: torch.Tensor | None = None):
        z, h = self.encode(self.cnn(depth) if depth_features is None else depth_features, z_prop, h)
        rough, refined = self.decode(z)
        return rough, refined, h


class DepthGRU(nn.Module):
    """w/o T-RCr: the depth frames through the same CNN and a GRU, no reconstruction (a 2D-GRU encoding).

    forward(depth (B, 2, H, W), h (B, 128)) -> (z (B, 128), h')."""

    def __init__(self, frames: int, height: int, width: int) -> None:
        super().__init__()
        self.cnn = DepthCNN(frames, height, width)
        self.memory = Recurrent(self.cnn.out_dim, True)

    def forward(self, depth: torch.Tensor, h: torch.Tensor, depth_features: torch.Tensor | None = None):
        return self.memory(self.cnn(depth) if depth_features is None else depth_features, h)


class MapEncoder(nn.Module):
    """(B, 33, 17) map -> (B, 45, 64) tokens (Table 5 map CNN, read as in the module doc), each plus a learnable
    embedding of its zone when ``positions`` (``ModelConfig.map_positions``)."""

    def __init__(self, positions: bool = True) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(1, 32, 7, 2, 3), nn.ELU(inplace=True), nn.MaxPool2d(3, 1, 1),
                                 nn.Conv2d(32, 64, 3, 2, 1), nn.ELU(inplace=True))
        self.to(memory_format=torch.channels_last)
        n = conv_out(conv_out(BODY_SHAPE[0], 7, 2, 3), 3, 2, 1) * conv_out(conv_out(BODY_SHAPE[1], 7, 2, 3), 3, 2, 1)
        self.pos = nn.Parameter(torch.zeros(n, TOKEN)) if positions else None

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        # a checkpoint written before the embedding existed: zeros, i.e. exactly the model it was
        if self.pos is not None and prefix + "pos" not in state_dict:
            state_dict[prefix + "pos"] = torch.zeros_like(self.pos)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward(self, hmap: torch.Tensor) -> torch.Tensor:
        x = self.net(hmap[:, None].contiguous(memory_format=torch.channels_last)).flatten(2).transpose(1, 2)
        return x if self.pos is None else x + POS_GAIN * self.pos


class Fusion(nn.Module):
    """z^tf = L(SA(z^prop, z^map)): one pre-norm self-attention layer (1 head, 64-wide tokens) over the
    proprioception token and the map tokens, pooled, then MLP [256, 256] and a linear layer.

    forward(z_prop (B, 128), tokens (B, T >= 1, 64)) -> (B, 128)."""

    def __init__(self) -> None:
        super().__init__()
        self.prop_token = nn.Linear(HIDDEN, TOKEN)
        self.norm = nn.LayerNorm(TOKEN)
        self.qkv = nn.Linear(TOKEN, 3 * TOKEN)
        self.attn_out = nn.Linear(TOKEN, TOKEN)
        self.mlp = mlp(2 * TOKEN, (256,), 256)
        self.out = nn.Linear(256, HIDDEN)

    def forward(self, z_prop: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        p = self.prop_token(z_prop)[:, None]
        x = torch.cat([p, tokens], 1)  # (B, N, 64), the proprioception token first
        n, d = x.shape[1:]
        xn = self.norm(x)
        # single head; q, k, v as three products of qkv's rows (no (B, N, 192) output to split, nor its gradient to
        # concatenate), the 1/sqrt(d) scale folded into q's
        w, b, s = self.qkv.weight, self.qkv.bias, d ** -0.5
        q = nn.functional.linear(xn, w[:d] * s, b[:d] * s)
        k = nn.functional.linear(xn, w[d:2 * d], b[d:2 * d])
        v = nn.functional.linear(xn, w[2 * d:], b[2 * d:])
        att = torch.softmax(torch.bmm(q, k.transpose(1, 2)), -1)  # (B, N, N)
        # The layer is x + attn_out(att v), pooled to [row 0, mean of rows 1..N-1]. The pooling is linear, so it is
        # applied to att's rows first: v and attn_out then see 2 rows per sample, not N (the same maths; forward +
        # backward of the campaign's minibatch of 6,144 samples 1.27 -> 0.88 s on the 2-core host, docs/model.md)
        pooled = torch.cat([p, tokens.mean(1, keepdim=True)], 1) + self.attn_out(
            torch.bmm(torch.matmul(_pool_rows(n, att), att), v))
        return self.out(nn.functional.elu(self.mlp(pooled.flatten(1)), inplace=True))


def _pool_rows(n: int, like: torch.Tensor) -> torch.Tensor:
    """(2, n): row 0 picks token 0, row 1 averages tokens 1..n-1."""
    pool = torch.zeros(2, n, dtype=like.dtype, device=like.device)
    pool[0, 0] = 1.0
    pool[1, 1:] = 1.0 / (n - 1)
    return pool


class IEEstimator(nn.Module):
    """Implicit-explicit estimator.

    z^prop = GRU(MLP(o^H1)); z^tf = L(SA(z^prop, CNN(H^map))); z = reparam(L(z^tf)); v = L(z^tf);
    z^b = L(z^tf), H^b = MLP(z^b); z^f = L(z^tf), H^f = MLP(z^f); o_{t+1} = MLP([z, v, z^f, z^b]).
    ``encode_prop`` and ``estimate`` split one step so that T-RCr can use z^prop in between.
    """

    def __init__(self, cfg: ModelConfig, history: int, use_map: bool, extra_dim: int = 0) -> None:
        super().__init__()
        L = cfg.latent_dim
        self.latent = L
        self.prop_mlp = mlp(history * PROPRIO_DIM, (256,), 128)
        self.prop_gru = Recurrent(128, True)
        self.map_encoder = MapEncoder(cfg.map_positions) if use_map else None
        self.extra = nn.Linear(extra_dim, TOKEN) if extra_dim else None  # w/o T-RCr: the depth GRU as a token
        self.fusion = Fusion()
        self.z_head = nn.Linear(HIDDEN, 2 * L)
        self.v_head = nn.Linear(HIDDEN, 3)
        self.zb_head = nn.Linear(HIDDEN, L)
        self.zf_head = nn.Linear(HIDDEN, L)
        self.hb_dec = mlp(L, (64, 128), HB)
        self.hf_dec = mlp(L, (64, 128), HF if cfg.foot_target == "heightmap" else 4)
        self.next_obs = mlp(3 * L + 3, (64, 128), PROPRIO_DIM)

    def encode_prop(self, history: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """history (B, H1*45), h (B, 128) -> z^prop (B, 128), h'."""
        return self.prop_gru(nn.functional.elu(self.prop_mlp(history), inplace=True), h)

    def estimate(self, z_prop: torch.Tensor, hmap: torch.Tensor | None, extra: torch.Tensor | None = None,
                 sample: bool = False, gen: torch.Generator | None = None,
                 noise: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """z_prop (B, 128), hmap (B, 33, 17) -> the estimates; ``sample`` draws z by reparameterisation
        (training), else z is the mean. ``noise`` (B, latent) is the standard normal draw to use (else drawn
        from ``gen``)."""
        tokens = self.map_encoder(hmap) if self.map_encoder is not None else None
        if self.extra is not None:
            e = self.extra(extra)[:, None]
            tokens = e if tokens is None else torch.cat([tokens, e], 1)
        zt = self.fusion(z_prop, tokens)
        mu, logvar = self.z_head(zt).chunk(2, -1)
        logvar = logvar.clamp(-10.0, 4.0)
        if sample and noise is None:
            noise = torch.randn(mu.shape, generator=gen)
        z = mu + noise * (0.5 * logvar).exp() if sample else mu
        v, zb, zf = self.v_head(zt), self.zb_head(zt), self.zf_head(zt)
        return {"z": z, "mu": mu, "logvar": logvar, "v": v, "zb": zb, "zf": zf,
                "hb": self.hb_dec(zb).view(-1, *BODY_SHAPE), "hf": self.hf_dec(zf),
                "next_obs": self.next_obs(torch.cat([z, v, zf, zb], -1))}


def _unroll(cell: Recurrent, x: torch.Tensor, h: torch.Tensor, keep: torch.Tensor):
    """``cell`` over inputs x (T, B, in) from state h (B, 128): outputs (T, B, 128) and the last state, the state
    multiplied by ``keep`` (T, B, 1) after every step (0 where an episode ended)."""
    ys = []
    # unbind, not x[t]: the gradient of T selects is T zero-filled (T, B, in) tensors summed, of one unbind a stack
    for xt, kt in zip(x.unbind(0), keep.unbind(0)):
        y, h = cell(xt, h)
        ys.append(y)
        h = h * kt
    return torch.stack(ys), h


class PaperPolicy(nn.Module):
    """The whole deployable model plus the critic.

    One control step (:meth:`step`): z^prop from the proprioceptive history; T-RCr turns the depth frames and
    z^prop into H^rough and H^refined; the estimator encodes H^map (H^refined, or the ground truth where
    ``use_gt`` says so: AdaSmpl and HMap GT) with z^prop; the actor maps [o_t, z, v, z^f, z^b] (o_t normalised,
    z at its mean) to the action mean. Recurrent state: {'prop': (B, 128), 'trcr': (B, 128)}.
    """

    def __init__(self, cfg: ModelConfig, history: int, critic_dim: int, depth_shape: tuple[int, int, int],
                 actor_hidden: tuple[int, ...] = (512, 256, 128), critic_hidden: tuple[int, ...] = (512, 256, 128),
                 init_noise_std: float = 1.0) -> None:
        super().__init__()
        from sparsewalk.algo.normalizer import RunningNorm

        self.cfg, self.history = cfg, history
        frames, height, width = depth_shape
        self.source = cfg.map_source
        self.trcr = TerrainReconstructor(cfg, frames, height, width) if self.source == "reconstruction" else None
        self.depth_gru = DepthGRU(frames, height, width) if self.source == "depth_gru" else None
        self.estimator = IEEstimator(cfg, history, use_map=self.source != "depth_gru",
                                     extra_dim=HIDDEN if self.source == "depth_gru" else 0)
        self.prop_norm = RunningNorm(history * PROPRIO_DIM)
        self.critic_norm = RunningNorm(critic_dim)
        self.actor = mlp(PROPRIO_DIM + 3 * cfg.latent_dim + 3, actor_hidden, 12)
        self.critic = mlp(critic_dim, critic_hidden, 1)
        self.log_std = nn.Parameter(torch.full((12,), float(torch.log(torch.tensor(init_noise_std)))))

    @classmethod
    def from_config(cls, cfg) -> "PaperPolicy":
        """The policy a :class:`~sparsewalk.config.Config` describes (model, o_t history, critic input, depth
        frames, PPO network sizes)."""
        from sparsewalk.env.observations import obs_dims

        dc, p = cfg.env.depth, cfg.ppo
        return cls(cfg.model, cfg.env.obs.history, obs_dims(cfg.env)[1], (dc.frames, dc.height, dc.width),
                   p.actor_hidden, p.critic_hidden, p.init_noise_std)

    def initial_state(self, batch: int) -> dict[str, torch.Tensor]:
        return {"prop": torch.zeros(batch, HIDDEN), "trcr": torch.zeros(batch, HIDDEN)}

    def step(self, history: torch.Tensor, depth: torch.Tensor | None, state: dict[str, torch.Tensor],
             gt_map: torch.Tensor | None = None, use_gt: torch.Tensor | None = None, sample: bool = False,
             gen: torch.Generator | None = None, depth_features: torch.Tensor | None = None) -> dict:
        """history (B, H1*45) raw (unnormalised) o^H1; depth (B, 2, H, W); gt_map (B, 33, 17); use_gt (B,)
        bool -> {'mean' (B, 12), 'actor_in' (B, 45 + 3 * latent + 3), 'rough', 'refined' (B, 33, 17) or None,
        'est' (estimates), 'state'}."""
        x = self.prop_norm(history)
        z_prop, h_prop = self.estimator.encode_prop(x, state["prop"])
        rough = refined = extra = None
        h_trcr = state["trcr"]
        if self.trcr is not None:
            rough, refined, h_trcr = self.trcr(depth, z_prop, h_trcr, depth_features)
            hmap = refined
            if use_gt is not None and gt_map is not None:
                hmap = torch.where(use_gt[:, None, None], gt_map, refined)
        elif self.depth_gru is not None:
            extra, h_trcr = self.depth_gru(depth, h_trcr, depth_features)
            hmap = None
        else:
            hmap = gt_map
        est = self.estimator.estimate(z_prop, hmap, extra, sample=sample, gen=gen)
        # the actor sees the latent's mean (a sampled z would make PPO's ratios noisy); the sample feeds o_t+1
        actor_in = torch.cat([x[:, -PROPRIO_DIM:], est["mu"], est["v"], est["zf"], est["zb"]], -1)
        return {"mean": self.actor(actor_in), "actor_in": actor_in, "rough": rough, "refined": refined, "est": est,
                "state": {"prop": h_prop, "trcr": h_trcr}}

    def sequence(self, history: torch.Tensor, state: dict[str, torch.Tensor], dones: torch.Tensor,
                 gt_map: torch.Tensor | None = None, use_gt: torch.Tensor | None = None, sample: bool = False,
                 gen: torch.Generator | None = None, depth_features: torch.Tensor | None = None,
                 depth: torch.Tensor | None = None) -> dict:
        """:meth:`step` over T steps at once, with the recurrent states zeroed after each step where ``dones``
        (T, B) is 1, as a rollout's replay does. Inputs as :meth:`step`'s with a leading T; ``depth_features``
        (T, B, F), or ``depth`` (T, B, 2, H, W) for the CNN here. Returns :meth:`step`'s outputs stacked to
        (T, B, ...) ('est' flattened into the dict) and under 'state' the states after the last step, zeroed
        where it ended an episode.

        The same maths as T calls of :meth:`step` (the tests hold them equal, the latent's noise included:
        it is drawn step by step from ``gen`` in the same order), but only the two GRU cells run step by step;
        every feed-forward block runs once on all T x B samples, which is what makes the update fast."""
        T, B = history.shape[:2]
        flat = lambda x: x.reshape(T * B, *x.shape[2:])  # noqa: E731
        e = self.estimator
        keep = (1.0 - dones.float())[..., None]
        x, z_prop, h_prop = self._prop_sequence(history, state["prop"], keep)
        h_mem = state["trcr"]
        rough = refined = extra = None
        if self.trcr is not None or self.depth_gru is not None:
            mem = self.trcr if self.trcr is not None else self.depth_gru
            if depth_features is None:
                depth_features = mem.cnn(flat(depth)).view(T, B, -1)
            z_mem, h_mem = self._memory_sequence(z_prop, depth_features, h_mem, keep)
            if self.trcr is not None:
                rough, refined = self.trcr.decode(flat(z_mem))
                hmap = refined
                if use_gt is not None and gt_map is not None:
                    hmap = torch.where(flat(use_gt)[:, None, None], flat(gt_map), refined)
                rough, refined = rough.view(T, B, *BODY_SHAPE), refined.view(T, B, *BODY_SHAPE)
            else:
                extra, hmap = flat(z_mem), None
        else:
            hmap = flat(gt_map)
            h_mem = h_mem * keep.prod(0)  # no memory of its own: the state only follows the episode ends
        noise = None
        if sample:
            noise = flat(torch.stack([torch.randn(B, e.latent, generator=gen) for _ in range(T)]))
        est = e.estimate(flat(z_prop), hmap, extra, sample=sample, gen=gen, noise=noise)
        actor_in = torch.cat([flat(x)[:, -PROPRIO_DIM:], est["mu"], est["v"], est["zf"], est["zb"]], -1)
        out = {k: v.view(T, B, *v.shape[1:]) for k, v in est.items()}
        out |= {"mean": self.actor(actor_in).view(T, B, -1), "actor_in": actor_in.view(T, B, -1),
                "rough": rough, "refined": refined, "state": {"prop": h_prop, "trcr": h_mem}}
        return out

    def _prop_sequence(self, history: torch.Tensor, h_prop: torch.Tensor, keep: torch.Tensor):
        """The proprioception encoder over T steps: raw o^H1 (T, B, D) -> (normalised o^H1, z^prop (T, B, 128),
        the last state); the MLP batched over T x B, the GRU step by step with the state times ``keep``."""
        T, B = history.shape[:2]
        x = self.prop_norm(history.reshape(T * B, -1))
        pre = nn.functional.elu(self.estimator.prop_mlp(x), inplace=True).view(T, B, -1)
        z_prop, h_prop = _unroll(self.estimator.prop_gru, pre, h_prop, keep)
        return x.view(T, B, -1), z_prop, h_prop

    def _memory_sequence(self, z_prop: torch.Tensor, depth_features: torch.Tensor, h: torch.Tensor,
                         keep: torch.Tensor):
        """T-RCr's memory (or the 2D-GRU of w/o T-RCr) over T steps: CNN features (T, B, F) and z^prop -> the
        memory's outputs (T, B, 128) and its last state."""
        mem = self.trcr if self.trcr is not None else self.depth_gru
        feats = depth_features
        if self.trcr is not None and self.trcr.use_prop:
            T, B = z_prop.shape[:2]
            z = nn.functional.elu(self.trcr.prop_mlp(z_prop.reshape(T * B, -1)), inplace=True).view(T, B, -1)
            feats = torch.cat([z, feats], -1)
        return _unroll(mem.memory, feats, h, keep)

    def reconstruct_sequence(self, history: torch.Tensor, state: dict[str, torch.Tensor], dones: torch.Tensor,
                             depth_features: torch.Tensor) -> dict:
        """T-RCr alone over T steps (its own training: ``--model.trcr-epochs``, ``pretrain --stage
        reconstructor``): z^prop from the proprioception encoder without gradient, so only the reconstructor
        learns. Inputs as :meth:`sequence`'s; returns 'rough', 'refined' (T, B, 33, 17), 'z' (T, B, 128) the
        memory's outputs z^depth that the decoders read, and 'state'. The same maths as T calls of :meth:`step`,
        the decoders batched over T x B."""
        T, B = history.shape[:2]
        keep = (1.0 - dones.float())[..., None]
        with torch.no_grad():
            _, z_prop, h_prop = self._prop_sequence(history, state["prop"], keep)
        z_mem, h_mem = self._memory_sequence(z_prop, depth_features, state["trcr"], keep)
        rough, refined = self.trcr.decode(z_mem.reshape(T * B, -1))
        return {"rough": rough.view(T, B, *BODY_SHAPE), "refined": refined.view(T, B, *BODY_SHAPE), "z": z_mem,
                "state": {"prop": h_prop, "trcr": h_mem}}

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.critic(self.critic_norm(critic_obs)).squeeze(-1)

    def modules_by_block(self) -> dict[str, nn.Module]:
        """The blocks of Table 5 (for ``sparsewalk info``)."""
        blocks: dict[str, nn.Module] = {}
        if self.trcr is not None:
            t = self.trcr
            blocks |= {"T-RCr depth CNN": t.cnn, "T-RCr memory (GRU)" if t.memory.gru else "T-RCr memory (MLP)":
                       t.memory, "T-RCr rough decoder": t.rough}
            if t.prop_mlp is not None:
                blocks["T-RCr proprioception MLP"] = t.prop_mlp
            if t.refine is not None:
                blocks["T-RCr U-Net refine"] = t.refine
        if self.depth_gru is not None:
            blocks["depth CNN + 2D-GRU (w/o T-RCr)"] = self.depth_gru
        e = self.estimator
        blocks["I-E proprioception encoder (MLP + GRU)"] = nn.ModuleList([e.prop_mlp, e.prop_gru])
        if e.map_encoder is not None:
            blocks["I-E map encoder (CNN)"] = e.map_encoder
        blocks["I-E fusion (self-attention + MLP + L)"] = e.fusion if e.extra is None else nn.ModuleList(
            [e.fusion, e.extra])
        blocks["I-E heads (z, v, z^b, z^f, H^b, H^f, o_t+1)"] = nn.ModuleList(
            [e.z_head, e.v_head, e.zb_head, e.zf_head, e.hb_dec, e.hf_dec, e.next_obs])
        blocks["actor MLP"] = self.actor
        blocks["critic MLP"] = self.critic
        return blocks
