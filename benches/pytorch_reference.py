#!/usr/bin/env python3
"""PyTorch reference for the two training-step benches, run on the same machine.

Mirrors, layer for layer, the models the Rust benches time:

  cyclevae  - benches/cyclevae_step.rs: two flat-MLP VAEs (hidden [1024, 512], GELU,
              latent 32) over 128 x 31 human and 128 x 12 robot trajectories, latent maps
              32 -> 128 -> 32, the full loss (reconstruction + KL, both cycles through
              the maps, mean matching, top-8 covariance-eigenvector matching by
              torch.linalg.eigh), Adam; batch 128 human + 128 robot.
  behavior  - benches/behavior.rs: input projection 31 -> 128, learned positions,
              nn.TransformerEncoder (4 pre-norm layers, 4 heads, MLP 512, GELU, causal
              mask), final layer norm, a 62-wide Gaussian head and its NLL, Adam; batch
              64 x 127 frames.

Usage: python3 benches/pytorch_reference.py {cyclevae,behavior} [--threads 2] [--reps 10]
Prints the median wall milliseconds per step (after two warm-up steps) and torch's version.
"""

import argparse
import math
import statistics
import time

import torch
from torch import nn

STEPS, HUMAN, ROBOT = 128, 31, 12


def mlp(widths):
    layers = []
    for i in range(len(widths) - 1):
        layers.append(nn.Linear(widths[i], widths[i + 1]))
        if i + 2 < len(widths):
            layers.append(nn.GELU())
    return nn.Sequential(*layers)


class Vae(nn.Module):
    def __init__(self, inputs, hidden=(1024, 512), latent=32):
        super().__init__()
        self.latent = latent
        self.encoder = mlp([inputs, *hidden, 2 * latent])
        self.decoder = mlp([latent, *reversed(hidden), inputs])

    def encode(self, x):
        h = self.encoder(x)
        return h[:, : self.latent], h[:, self.latent :]


def kl(mu, logvar):
    return 0.5 * (mu.square() + logvar.exp() - 1 - logvar).sum() / mu.shape[0]


def top_eigenvectors(x, k):
    centred = x - x.mean(0, keepdim=True)
    cov = centred.T @ centred / (x.shape[0] - 1)
    _, vectors = torch.linalg.eigh(cov)
    return vectors[:, -k:].flip(1)


def cyclevae_step_fn(batch=128, latent=32, k=8, kl_weight=1e-2, lam_cycle=1.0, lam_align=1e-2):
    # kl_weight: the value benches/cyclevae_step.rs passes to loss_terms.
    vae_h, vae_r = Vae(STEPS * HUMAN), Vae(STEPS * ROBOT)
    map_hr, map_rh = mlp([latent, 128, latent]), mlp([latent, 128, latent])
    params = [p for m in (vae_h, vae_r, map_hr, map_rh) for p in m.parameters()]
    adam = torch.optim.Adam(params, lr=1e-4)
    human = torch.randn(batch, STEPS * HUMAN)
    robot = torch.randn(batch, STEPS * ROBOT)

    def step():
        mu_h, lv_h = vae_h.encode(human)
        mu_r, lv_r = vae_r.encode(robot)
        z_h = mu_h + (0.5 * lv_h).exp() * torch.randn_like(mu_h)
        z_r = mu_r + (0.5 * lv_r).exp() * torch.randn_like(mu_r)
        to_r, to_h = map_hr(z_h), map_rh(z_r)
        dec_h = vae_h.decoder(torch.cat([z_h, to_h]))
        dec_r = vae_r.decoder(torch.cat([z_r, to_r]))
        mse = nn.functional.mse_loss
        recon = mse(dec_h[:batch], human) + mse(dec_r[:batch], robot)
        back_h = vae_h.decoder(map_rh(vae_r.encode(dec_r[batch:])[0]))
        back_r = vae_r.decoder(map_hr(vae_h.encode(dec_h[batch:])[0]))
        cycle = mse(back_h, human) + mse(back_r, robot)
        mapped = map_hr(mu_h)
        mean = (mapped.mean(0) - mu_r.mean(0)).square().sum()
        qa, qb = top_eigenvectors(mapped, k), top_eigenvectors(mu_r, k)
        signs = torch.sign((qa * qb).sum(0)).detach()
        signs[signs == 0] = 1
        cov = (qa * signs - qb).square().sum()
        loss = (
            recon
            + kl_weight * (kl(mu_h, lv_h) + kl(mu_r, lv_r))
            + lam_cycle * cycle
            + lam_align * (mean + cov)
        )
        adam.zero_grad(set_to_none=True)
        loss.backward()
        adam.step()
        return loss.item()

    return step


class Behavior(nn.Module):
    def __init__(self, d=128, layers=4, heads=4, mlp_width=512, context=128):
        super().__init__()
        self.input = nn.Linear(HUMAN, d)
        self.position = nn.Parameter(torch.randn(context, d) * 0.02)
        block = nn.TransformerEncoderLayer(
            d, heads, mlp_width, dropout=0.0, activation="gelu", batch_first=True, norm_first=True
        )
        self.blocks = nn.TransformerEncoder(block, layers, enable_nested_tensor=False)
        self.final_norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, 2 * HUMAN)

    def forward(self, x):
        t = x.shape[1]
        h = self.input(x) + self.position[:t]
        mask = nn.Transformer.generate_square_subsequent_mask(t)
        h = self.blocks(h, mask=mask, is_causal=True)
        out = self.head(self.final_norm(h))
        # Same head as model/behavior.rs: a residual mean and a tanh-bounded log-variance.
        return x + out[..., :HUMAN], 9.0 * torch.tanh(out[..., HUMAN:] / 9.0) - 5.0


def behavior_step_fn(batch=64, t=STEPS - 1):
    model = Behavior()
    adam = torch.optim.Adam(model.parameters(), lr=1e-4)
    x, y = torch.randn(batch, t, HUMAN) * 0.5, torch.randn(batch, t, HUMAN) * 0.5

    def step():
        mean, logvar = model(x)
        nll = 0.5 * (math.log(2 * math.pi) + logvar + (y - mean).square() * (-logvar).exp())
        loss = nll.mean()
        adam.zero_grad(set_to_none=True)
        loss.backward()
        adam.step()
        return loss.item()

    return step


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", choices=["cyclevae", "behavior"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    step = cyclevae_step_fn() if args.model == "cyclevae" else behavior_step_fn()
    for _ in range(2):
        step()
    times = []
    for _ in range(args.reps):
        start = time.perf_counter()
        step()
        times.append((time.perf_counter() - start) * 1e3)
    print(
        f"pytorch {torch.__version__} {args.model} train step: median {statistics.median(times):.1f} ms"
        f" over {args.reps} steps on {args.threads} threads"
    )


if __name__ == "__main__":
    main()
