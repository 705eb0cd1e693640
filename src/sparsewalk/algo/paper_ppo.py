"""Single-stage training of the paper's model: PPO plus the reconstruction and estimator losses, with
truncated BPTT over each rollout and AdaSmpl.

Every minibatch (a subset of the envs, all T steps of the rollout, replayed from the recurrent state the
rollout started with) takes one optimiser step on
    PPO surrogate + value_coef * value - entropy_coef * entropy
    + MSE(H^rough, H^b) + L1(H^refined, H^b)                       (T-RCr)
    + MSE(v, v_gt) + MSE(H^b_hat, H^b) + MSE(H^f_hat, H^f or clearance) + MSE(o_t+1_hat, o_t+1)
    + kl_weight * KL(q(z) || N(0, I))                              (I-E estimator).
Recurrent states are zeroed after every episode end, in the rollout and in the replay alike.
"""

from __future__ import annotations

import math
from collections import deque

import torch

from sparsewalk.algo.ppo import PPO, ppo_loss
from sparsewalk.algo.storage import StepBuffers, subset_size
from sparsewalk.config import ModelConfig, PPOConfig
from sparsewalk.env.observations import PRIVILEGED_DIM, PROPRIO_DIM
from sparsewalk.models.paper import HB, PaperPolicy
from sparsewalk.sensors.heightmap import BODY_SHAPE

HB_SLICE = slice(PROPRIO_DIM + PRIVILEGED_DIM, PROPRIO_DIM + PRIVILEGED_DIM + HB)
"""Where H^b sits in the critic input [o_t, v, contacts, H^b, H^f]."""
HF_SLICE = slice(PROPRIO_DIM + PRIVILEGED_DIM + HB, None)
V_SLICE = slice(PROPRIO_DIM, PROPRIO_DIM + 3)


def targets_from_critic(critic_obs: torch.Tensor) -> dict[str, torch.Tensor]:
    """Supervision targets from the clean critic input: H^b (.., 33, 17), H^f (.., 100), v (.., 3), o_t."""
    return {"hb": critic_obs[..., HB_SLICE].unflatten(-1, BODY_SHAPE), "hf": critic_obs[..., HF_SLICE],
            "v": critic_obs[..., V_SLICE], "o": critic_obs[..., :PROPRIO_DIM]}


def teacher_input(history: torch.Tensor, critic_obs: torch.Tensor) -> torch.Tensor:
    """The input of an ``hmap_gt`` teacher (distillation): the (noisy) o_t history and the ground-truth H^b, H^f,
    which the critic input [o_t, v, contacts, H^b, H^f] carries."""
    return torch.cat([history, critic_obs[..., HB_SLICE.start:]], -1)


EDGE_DROP_M = 0.1
"""A cell of H^b is an edge cell when its 3 x 3 neighbourhood spans more than this height [m]: both sides of a
drop, so a 10 cm slit (two cells at 5 cm) is all edge."""


def edge_cells(hb: torch.Tensor) -> torch.Tensor:
    """(.., rows, cols) bool: the cells of the maps ``hb`` whose 3 x 3 neighbourhood spans more than
    :data:`EDGE_DROP_M` (the map's border cells look only at the neighbours the map has)."""
    x = hb.reshape(-1, 1, *hb.shape[-2:])
    hi = torch.nn.functional.max_pool2d(x, 3, stride=1, padding=1)
    lo = -torch.nn.functional.max_pool2d(-x, 3, stride=1, padding=1)
    return ((hi - lo) > EDGE_DROP_M).reshape(hb.shape)


def map_losses(rough: torch.Tensor, refined: torch.Tensor, hb: torch.Tensor,
               use_refine: bool, edge_weight: float = 0.0) -> dict[str, torch.Tensor]:
    """T-RCr's supervision: MSE(H^rough, H^b), and L1(H^refined, H^b) when it has a refine decoder.

    ``edge_weight`` w > 0 weighs the edge cells (:func:`edge_cells` of H^b) 1 + w times the others, each loss a
    weighted mean (so a map with no edges has the paper's loss). 0: the paper's unweighted means."""
    if edge_weight > 0:
        w = 1.0 + edge_weight * edge_cells(hb).to(hb.dtype)
        mean = lambda e: (w * e).sum() / w.sum()  # noqa: E731
    else:
        mean = torch.mean
    L = {"rough_mse": mean((rough - hb).square())}
    if use_refine:
        L["refined_l1"] = mean((refined - hb).abs())
    return L


class AdaSmpl:
    """p_smpl = tanh(CV(R)) over the returns R of the last ``window`` finished episodes (all terrain classes
    together); each env draws per episode whether its policy sees the ground-truth map instead of the
    reconstruction. Until ``window // 4`` episodes have finished, p_smpl is 1. ``max_p`` caps p_smpl (1: no cap,
    the paper's rule)."""

    def __init__(self, num_envs: int, window: int, enabled: bool, gen: torch.Generator, max_p: float = 1.0) -> None:
        self.enabled, self.gen, self.max_p = enabled, gen, max_p
        self.returns: deque[float] = deque(maxlen=window)
        self.use_gt = torch.ones(num_envs, dtype=torch.bool) if enabled else torch.zeros(num_envs, dtype=torch.bool)

    @property
    def p(self) -> float:
        if not self.enabled:
            return 0.0
        if len(self.returns) < max(2, self.returns.maxlen // 4):
            return self.max_p
        r = torch.tensor(list(self.returns))
        mean = r.mean().abs().item()
        cv = r.std().item() / mean if mean > 1e-8 else math.inf
        return min(math.tanh(cv), self.max_p)

    def episodes_ended(self, ids: torch.Tensor, returns: torch.Tensor) -> None:
        if not self.enabled or len(ids) == 0:
            return
        self.returns.extend(returns.tolist())
        self.use_gt[ids] = torch.rand(len(ids), generator=self.gen) < self.p

    def state_dict(self) -> dict:
        return {"returns": list(self.returns), "use_gt": self.use_gt.clone()}

    def load_state_dict(self, st: dict) -> None:
        self.returns.clear()
        self.returns.extend(st["returns"])
        self.use_gt = st["use_gt"].clone()


class SequenceStorage(StepBuffers):
    """(T, N, ...) buffers of one rollout plus the recurrent state it started from."""

    def __init__(self, T: int, N: int, history_dim: int, critic_dim: int, depth_shape: tuple[int, ...] | None,
                 foot_dim: int, actor_dim: int) -> None:
        self.T, self.N = T, N
        z = torch.zeros
        self.history = z(T, N, history_dim)
        self.actor_in = z(T, N, actor_dim)
        self.critic_obs = z(T, N, critic_dim)
        self.next_obs = z(T, N, PROPRIO_DIM)
        self.next_valid = z(T, N)
        self.foot_target = z(T, N, foot_dim)
        self.depth = z(T, N, *depth_shape, dtype=torch.float16) if depth_shape else None
        self.new_frame = torch.ones(T, N, dtype=torch.bool)
        self.use_gt = torch.zeros(T, N, dtype=torch.bool)
        self.teacher_mu = z(T, N, 12)
        self.actions = z(T, N, 12)
        self.log_probs = z(T, N)
        self.mu = z(T, N, 12)
        self.sigma = z(T, N, 12)
        self.values = z(T, N)
        self.rewards = z(T, N)
        self.dones = z(T, N)
        self.advantages = z(T, N)
        self.returns = z(T, N)
        self.h0: dict[str, torch.Tensor] = {}
        self.step = 0


class PaperPPO(PPO):
    """Owns the optimiser; :meth:`update` replays every rollout sequence from its start state."""

    def __init__(self, policy: PaperPolicy, cfg: PPOConfig, model: ModelConfig, distill: bool = False,
                 teacher_coef: float = 0.0) -> None:
        self.model = model
        super().__init__(policy, cfg)
        self.distill = distill and not teacher_coef
        """Distillation (``--train.teacher``): MSE to the teacher's action means (``st.teacher_mu``) and the
        value loss replace the PPO surrogate and entropy; the learning rate stays fixed."""
        self.teacher_coef = float(teacher_coef)
        """Kickstarting (``--train.teacher-coef``): PPO as without a teacher, plus this weight x the MSE to the
        teacher's action means (0: none, or distillation when ``distill``)."""

    def param_groups(self) -> list[dict]:
        """With ``--model.trcr-lr``: T-RCr's parameters in a group of their own at that fixed rate."""
        lr, trcr = self.model.trcr_lr, self.policy.trcr
        if not lr or trcr is None:
            return super().param_groups()
        mine = {id(p) for p in trcr.parameters()}
        return [{"params": [p for p in self.policy.parameters() if id(p) not in mine]},
                {"params": list(trcr.parameters()), "fixed_lr": float(lr)}]

    def _depth_features(self, st: SequenceStorage, envs: torch.Tensor) -> torch.Tensor | None:
        """(T, B, F) depth CNN features of ``envs``, or None without a camera. The CNN runs once per distinct
        frame pair (frames change at 10 Hz, and at resets); the features are forward-filled along time."""
        if st.depth is None:
            return None
        pol = self.policy
        cnn = pol.trcr.cnn if pol.trcr is not None else pol.depth_gru.cnn
        new = st.new_frame[:, envs]
        new[0] = True
        T, B = new.shape
        t_new, b_new = new.nonzero(as_tuple=True)  # row-major: the order of the flat (T x B) positions
        f = cnn(st.depth[t_new, envs[b_new]].float())  # only the new frames are gathered from the storage
        idx = t_new * B + b_new
        pos = torch.arange(T * B).view(T, B)
        last = torch.where(new, pos, torch.zeros_like(pos)).cummax(0).values  # last new frame at or before t
        rank = torch.full((T * B,), -1, dtype=torch.long)
        rank[idx] = torch.arange(len(idx))
        return f[rank[last.reshape(-1)]].view(T, B, -1)

    def replay(self, st: SequenceStorage, envs: torch.Tensor, gen: torch.Generator) -> dict[str, torch.Tensor]:
        """Run the policy over all T steps of ``envs`` (:meth:`PaperPolicy.sequence`: the GRUs step by step, every
        other block batched over T x B); returns (T, B, ...) outputs, and under 'state' the recurrent states
        after the last step (zeroed where it ended an episode)."""
        h = {k: v[envs] for k, v in st.h0.items()}
        return self.policy.sequence(st.history[:, envs], h, st.dones[:, envs],
                                    gt_map=targets_from_critic(st.critic_obs[:, envs])["hb"],
                                    use_gt=st.use_gt[:, envs], sample=True, gen=gen,
                                    depth_features=self._depth_features(st, envs))

    def _ppo_losses(self, st: SequenceStorage, envs: torch.Tensor, mean: torch.Tensor) -> dict[str, torch.Tensor]:
        """PPO surrogate, value and entropy for the (T, B, 12) action means ``mean`` of ``envs``."""
        cfg, pol = self.cfg, self.policy
        sel = lambda x: x[:, envs]  # noqa: E731
        std = pol.log_std.exp().expand_as(mean)
        dist = torch.distributions.Normal(mean, std)
        log_probs = dist.log_prob(sel(st.actions)).sum(-1)
        values = pol.value(sel(st.critic_obs))
        adv = sel(st.advantages)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        ppo = ppo_loss(log_probs, sel(st.log_probs), adv, values, sel(st.values), sel(st.returns),
                       dist.entropy().sum(-1), cfg)
        L = {"ppo": ppo.total, "surrogate": ppo.surrogate, "value": ppo.value, "entropy": ppo.entropy,
             "total": ppo.total}
        with torch.no_grad():
            s_old, m_old = sel(st.sigma), sel(st.mu)
            L["approx_kl"] = (torch.log(std / s_old) + (s_old.square() + (m_old - mean).square())
                              / (2 * std.square()) - 0.5).sum(-1).mean()
        return L

    def reconstruction_losses(self, st: SequenceStorage, envs: torch.Tensor) -> dict[str, torch.Tensor]:
        """T-RCr alone replayed over all T steps of ``envs`` (``--model.trcr-epochs``): z^prop comes from the
        proprioception encoder without gradient, so only the reconstructor learns, from the rough MSE + the
        refined L1 against H^b. Same start states and episode-end resets as :meth:`replay`."""
        pol = self.policy
        out = pol.reconstruct_sequence(st.history[:, envs], {k: v[envs] for k, v in st.h0.items()},
                                       st.dones[:, envs], self._depth_features(st, envs))
        rough, refined = out["rough"], out["refined"]
        hb = targets_from_critic(st.critic_obs[:, envs])["hb"]
        L = {f"trcr_{k}": v for k, v in map_losses(rough, refined, hb, pol.trcr.use_refine,
                                                      self.model.recon_edge_weight).items()}
        L["total"] = sum(L.values())
        return L

    def actor_losses(self, st: SequenceStorage, envs: torch.Tensor) -> dict[str, torch.Tensor]:
        """PPO alone (with kickstarting's action MSE), on the actor inputs recorded in the rollout: only the
        actor, critic and std learn."""
        mean = self.policy.actor(st.actor_in[:, envs])
        L = self._ppo_losses(st, envs, mean)
        if self.teacher_coef:
            L["action_mse"] = self._action_mse(st, envs, mean)
            L["total"] = L["total"] + self.teacher_coef * L["action_mse"]
        return L

    @staticmethod
    def _action_mse(st: SequenceStorage, envs: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
        """MSE of the (T, B, 12) action means ``mean`` of ``envs`` to the teacher's recorded ones."""
        return (mean - st.teacher_mu[:, envs]).square().mean()

    def supervised_losses(self, st: SequenceStorage, envs: torch.Tensor, out: dict) -> dict[str, torch.Tensor]:
        """The losses of a :meth:`replay` output ``out`` that need no returns: T-RCr's, the estimator's, the KL of
        its latent and, when distilling, the MSE to the teacher's action means. Their sum (the ``_mse`` and
        ``_l1`` terms plus ``kl_weight`` x KL) is under 'aux'. The offline pre-training
        (:mod:`sparsewalk.train.pretrain`) optimises exactly this."""
        pol = self.policy
        sel = lambda x: x[:, envs]  # noqa: E731
        tg = targets_from_critic(sel(st.critic_obs))
        L = {}
        if out["rough"] is not None:
            L |= map_losses(out["rough"], out["refined"], tg["hb"], pol.trcr.use_refine, self.model.recon_edge_weight)
        L["v_mse"] = (out["v"] - tg["v"]).square().mean()
        L["hb_mse"] = (out["hb"] - tg["hb"]).square().mean()
        L["hf_mse"] = (out["hf"] - sel(st.foot_target)).square().mean()
        valid = sel(st.next_valid)
        L["next_obs_mse"] = ((out["next_obs"] - sel(st.next_obs)).square().mean(-1) * valid).sum() / valid.sum().clamp(
            min=1.0)
        mu, logvar = out["mu"], out["logvar"]
        L["kl"] = (-0.5 * (1 + logvar - mu.square() - logvar.exp()).sum(-1)).mean()
        L["aux"] = sum(v for k, v in L.items() if k.endswith(("_mse", "_l1"))) + self.model.kl_weight * L["kl"]
        if self.distill or self.teacher_coef:
            L["action_mse"] = self._action_mse(st, envs, out["mean"])
            L["aux"] = L["aux"] + (self.teacher_coef or 1.0) * L["action_mse"]
        return L

    def losses(self, st: SequenceStorage, envs: torch.Tensor, gen: torch.Generator) -> dict[str, torch.Tensor]:
        """Every loss of the joint step: the whole model replayed over all T steps of ``envs``."""
        out = self.replay(st, envs, gen)
        L = self._ppo_losses(st, envs, out["mean"])
        if self.distill:  # the surrogate and entropy are not optimised: keep them out of the logs
            L = {k: v for k, v in L.items() if k not in ("ppo", "surrogate", "entropy", "total")}
        L |= self.supervised_losses(st, envs, out)
        aux = L.pop("aux")
        L["total"] = (self.cfg.value_coef * L["value"] if self.distill else L["ppo"]) + aux
        return L

    def update(self, st: SequenceStorage, gen: torch.Generator) -> dict[str, float]:
        cfg = self.cfg
        sums: dict[str, float] = {}
        counts: dict[str, int] = {}
        per = max(1, subset_size(st.N, cfg.sample_share) // cfg.minibatches)  # envs per minibatch
        joint = self.model.joint_minibatches or cfg.epochs * cfg.minibatches

        def log(L: dict[str, torch.Tensor], skip: tuple[str, ...] = ()) -> None:
            for name, v in L.items():
                if name not in skip:
                    sums[name] = sums.get(name, 0.0) + float(v.detach())
                    counts[name] = counts.get(name, 0) + 1

        k = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(st.N, generator=gen)
            for i in range(cfg.minibatches):
                envs = perm[i * per: (i + 1) * per]
                L = self.losses(st, envs, gen) if k < joint or self.distill else self.actor_losses(st, envs)
                if not self.distill:
                    self.adapt_learning_rate(L["approx_kl"])
                self._step(L["total"])
                log(L)
                k += 1
        for _ in range(self.model.trcr_epochs):
            perm = torch.randperm(st.N, generator=gen)
            for i in range(cfg.minibatches):
                L = self.reconstruction_losses(st, perm[i * per: (i + 1) * per])
                self._step(L["total"])
                log(L, skip=("total",))  # loss/total stays the joint step's
        out = {("ppo/kl" if n == "approx_kl" else f"loss/{n}"): v / counts[n] for n, v in sums.items()}
        out["ppo/joint_minibatches"] = float(min(joint, k))
        out["ppo/learning_rate"] = self.learning_rate
        out["ppo/action_std"] = self.policy.log_std.exp().mean().item()
        return out
