"""Where one PPO minibatch step and one rollout step spend their CPU time, part by part.

    python benchmarks/bench_update_parts.py [--rounds 9] [--compile]

On one torch thread, with the default PPOConfig (3 x 256 ReLU actor and critic) on paper-15's 18
observations: each part is run alone, the parts alternate round by round, and each figure is the
median over rounds of the CPU microseconds (time.process_time) per call, so a machine shared with
other jobs disturbs it little. Parts of a minibatch step of 1,024 samples:

- the networks' forward and backward passes (``MLPPass``, both networks), and the same matmul work
  at the rate of a bare 1024 x 256 x 256 product (the probe of bench_train.py); one of the passes'
  large products of each kind, their skinny first and last layers, their elementwise work;
- the PPO loss on the networks' outputs, forward and backward (autograd), and with ``--compile``
  the same loss through ``torch.compile`` (its compile time printed);
- the fused Adam step, the gradient-norm clipping.

Parts of a rollout step of 32 envs: ``PPO.act`` whole, and the actor's forward pass through the
weights' transposed views (as ``MLPPass`` runs it) against contiguous copies of the transposes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from hppo_uav.learners.ppo import PPO, MLPPass, PPOConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_train import mlp_flops_per_sample

OBS, ACT, ROWS, ENVS = 18, 2, 1024, 32


def cpu_us(fn, calls: int) -> float:
    fn()
    t0 = time.process_time()
    for _ in range(calls):
        fn()
    return (time.process_time() - t0) / calls * 1e6


def loss_of(actor_out, log_std, critic_out, act, logp_old, adv, ret, clip: float = 0.2):
    """The update's loss on the networks' outputs (flat PPO's defaults: no value clipping, no entropy)."""
    mean = actor_out
    dist = torch.distributions.Normal(mean, log_std.expand_as(mean).exp(), validate_args=False)
    ratio = (dist.log_prob(act).sum(-1) - logp_old).exp()
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = torch.max(-adv * ratio, -adv * ratio.clamp(1 - clip, 1 + clip)).mean()
    return pg + 0.5 * (0.5 * (critic_out.squeeze(-1) - ret).square().mean())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=9)
    p.add_argument("--compile", action="store_true", help="also time the loss through torch.compile")
    args = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = PPOConfig()
    learner = PPO(OBS, ACT, cfg, ENVS, 128)
    model = learner.model
    params = list(model.parameters())
    x = torch.randn(ROWS, OBS)
    passes = [(MLPPass(model.actor, cfg.activation), torch.ones(ROWS, ACT)),
              (MLPPass(model.critic, cfg.activation), torch.ones(ROWS, 1))]
    flops = ROWS * sum(mlp_flops_per_sample(OBS, cfg.hidden, out) for out in (ACT, 1))
    a, b = torch.randn(ROWS, 256), torch.randn(256, 256)
    batch = [torch.randn(ROWS, ACT), torch.randn(ROWS), torch.randn(ROWS), torch.randn(ROWS)]

    def run_passes():
        with torch.no_grad():
            for mlp_pass, grad in passes:
                mlp_pass.forward(x)
                mlp_pass.backward(grad)

    def loss_step(fn):
        def run():
            outs = [torch.randn(ROWS, ACT).requires_grad_(), model.log_std, torch.randn(ROWS, 1).requires_grad_()]
            fn(outs[0], outs[1], outs[2], *batch).backward()
        return run

    for p_ in params:
        p_.grad = torch.randn_like(p_)
    obs = np.random.default_rng(0).normal(size=(ENVS, OBS)).astype(np.float32)
    xn = torch.randn(ENVS, OBS)
    actor = [m for m in model.actor if isinstance(m, nn.Linear)]

    def actor_forward(transposed: bool):
        weights = ([m.weight.detach().t().contiguous() for m in actor] if transposed
                   else [m.weight.detach().t() for m in actor])
        outs = [torch.empty(ENVS, m.out_features) for m in actor]

        def run():
            h = xn
            for j, m in enumerate(actor):
                torch.addmm(m.bias.detach(), h, weights[j], out=outs[j])
                if j < len(actor) - 1:
                    outs[j].relu_()
                h = outs[j]
        return run

    h, g = torch.randn(ROWS, 256).relu_(), torch.randn(ROWS, 256)
    w, bias, out, gw = torch.randn(256, 256), torch.randn(256), torch.empty(ROWS, 256), torch.empty(256, 256)
    w_in, w_out, b_out, out2 = torch.randn(256, OBS), torch.randn(ACT, 256), torch.randn(ACT), torch.empty(ROWS, ACT)
    parts = {
        "minibatch: both networks' passes": (run_passes, 20),
        "one large product: forward (addmm, 1024 x 256 x 256)": (lambda: torch.addmm(bias, h, w.t(), out=out), 20),
        "one large product: weight gradient": (lambda: torch.mm(g.t(), h, out=gw), 20),
        "one large product: input gradient": (lambda: torch.mm(g, w, out=out), 20),
        "skinny: first layer forward (18 inputs)": (lambda: torch.addmm(bias, x, w_in.t(), out=out), 100),
        "skinny: last layer forward (2 outputs)": (lambda: torch.addmm(b_out, h, w_out.t(), out=out2), 100),
        "elementwise: ReLU in place (1024 x 256)": (lambda: out.relu_(), 100),
        "elementwise: ReLU backward in place": (
            lambda: torch.ops.aten.threshold_backward.grad_input(g, h, 0, grad_input=g), 100),
        "elementwise: bias gradient (column sum)": (lambda: torch.sum(g, 0), 100),
        "minibatch: the passes' matmul work at the probe's rate": (lambda: a @ b, 20),
        "minibatch: loss forward + backward (autograd)": (loss_step(loss_of), 100),
        "minibatch: fused Adam step": (lambda: learner.optimizer.step(), 100),
        "minibatch: clip_grad_norm_": (lambda: nn.utils.clip_grad_norm_(params, cfg.max_grad_norm, foreach=True), 100),
        "rollout: PPO.act, 32 envs": (lambda: learner.act(obs, update_stats=False), 300),
        "rollout: actor forward, transposed views": (actor_forward(False), 300),
        "rollout: actor forward, contiguous transposes": (actor_forward(True), 300),
    }
    if args.compile:
        t0 = time.perf_counter()
        compiled = torch.compile(loss_of)
        loss_step(compiled)()
        print(f"torch.compile of the loss: {time.perf_counter() - t0:.0f} s to compile")
        parts["minibatch: loss forward + backward (torch.compile)"] = (loss_step(compiled), 100)
    times: dict[str, list[float]] = {name: [] for name in parts}
    for _ in range(args.rounds):
        for name, (fn, calls) in parts.items():
            times[name].append(cpu_us(fn, calls))
    med = {name: statistics.median(v) for name, v in times.items()}
    probe_rate = 2 * ROWS * 256 * 256 / med["minibatch: the passes' matmul work at the probe's rate"]
    med["minibatch: the passes' matmul work at the probe's rate"] = flops / probe_rate
    print(f"CPU microseconds per call, median of {args.rounds} alternating rounds, 1 torch thread")
    print("| part | CPU us |")
    print("|---|---|")
    for name, us in med.items():
        print(f"| {name} | {us:,.0f} |")
    share = med["minibatch: the passes' matmul work at the probe's rate"] / med["minibatch: both networks' passes"]
    print(f"the passes run at {share:.0%} of the probe's matmul rate ({flops / 1e9:.2f} GFLOP per minibatch)")


if __name__ == "__main__":
    main()
