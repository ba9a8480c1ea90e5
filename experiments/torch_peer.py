"""The peer for the benchmark: the same pixel DDPG update in plain PyTorch.

Same shapes as `cmc_jax.networks` for a given AgentConfig (encoder convs + dense to phi, decoder
dense + convs to the image, upsampling as `decoder_upsample` says: nearest + conv, or transposed
convs; critic head on concat(phi, a), actor with tanh),
same losses (L_combined = lambda_rec L_rec + lambda_critic L_critic, DDPG actor through Q with the
encoder held fixed, soft target updates), same batch and number of updates. A plain loop rather
than Stable-Baselines3: SB3's DDPG shares no encoder between critic and actor and has no
reconstruction loss, so timing it would time a different algorithm.

Only used by experiments/bench.py; torch is not a dependency of the project.
"""

from __future__ import annotations

import copy
import time

import numpy as np


def _conv_sizes(size, strides):
    sizes = [size]
    for s in strides:
        sizes.append(-(-sizes[-1] // s))
    return sizes


def build(cfg, image_shape, action_size, device):
    import torch
    from torch import nn

    h, w, c = image_shape
    k, pad = cfg.kernel_size, cfg.kernel_size // 2
    hs, ws = _conv_sizes(h, cfg.conv_strides), _conv_sizes(w, cfg.conv_strides)

    class Encoder(nn.Module):
        def __init__(self):
            super().__init__()
            layers, cin = [], c
            for f, s in zip(cfg.conv_features, cfg.conv_strides, strict=True):
                layers += [nn.Conv2d(cin, f, k, stride=s, padding=pad), nn.ReLU()]
                cin = f
            self.convs = nn.Sequential(*layers)
            self.dense = nn.Linear(cin * hs[-1] * ws[-1], cfg.latent_dim)

        def forward(self, x):
            x = self.convs(x.float() / 255.0)
            return torch.relu(self.dense(x.flatten(1)))

    class Decoder(nn.Module):
        def __init__(self):
            super().__init__()
            c0 = cfg.conv_features[-1]
            self.c0 = c0
            self.dense = nn.Linear(cfg.latent_dim, hs[-1] * ws[-1] * c0)
            outs = list(cfg.decoder_features) + [c]
            n = len(cfg.conv_strides)
            strides = list(reversed(cfg.conv_strides)) + [1] * (len(outs) - n)
            self.layers = nn.ModuleList()
            self.crops = []
            cin = c0
            for j, (f, s) in enumerate(zip(outs, strides, strict=True)):
                if s == 1:
                    self.layers.append(nn.Conv2d(cin, f, k, padding=pad))
                    self.crops.append(None)
                elif cfg.decoder_upsample == "repeat":  # nearest x s, then a stride-1 conv
                    up = nn.Upsample(scale_factor=s, mode="nearest")
                    self.layers.append(nn.Sequential(up, nn.Conv2d(cin, f, k, padding=pad)))
                    self.crops.append((hs[n - 1 - j], ws[n - 1 - j]))
                else:
                    self.layers.append(
                        nn.ConvTranspose2d(cin, f, k, stride=s, padding=pad, output_padding=s - 1)
                    )
                    self.crops.append((hs[n - 1 - j], ws[n - 1 - j]))
                cin = f

        def forward(self, phi):
            x = torch.relu(self.dense(phi)).view(-1, self.c0, hs[-1], ws[-1])
            for j, (layer, crop) in enumerate(zip(self.layers, self.crops, strict=True)):
                x = layer(x)
                if crop is not None:
                    x = x[:, :, : crop[0], : crop[1]]
                if j < len(self.layers) - 1:
                    x = torch.relu(x)
            return x

    def mlp(i, hidden, o, out_act=None):
        layers = [nn.Linear(i, hidden), nn.ReLU(), nn.Linear(hidden, o)]
        return nn.Sequential(*layers, *([out_act] if out_act else []))

    enc, dec = Encoder().to(device), Decoder().to(device)
    critic = mlp(cfg.latent_dim + action_size, cfg.critic_hidden, 1).to(device)
    actor = mlp(cfg.latent_dim, cfg.actor_hidden, action_size, nn.Tanh()).to(device)
    return enc, dec, critic, actor


def time_updates(cfg, image_shape, action_size, updates, repeats=3, device="cuda"):
    """Median seconds per DDPG update (batch cfg.batch_size) after a warm-up; no data loading."""
    import torch

    torch.manual_seed(0)
    enc, dec, critic, actor = build(cfg, image_shape, action_size, device)
    t_enc, t_critic, t_actor = (copy.deepcopy(m) for m in (enc, critic, actor))
    opt_c = torch.optim.Adam(
        [*enc.parameters(), *dec.parameters(), *critic.parameters()], lr=cfg.lr_critic
    )
    opt_a = torch.optim.Adam(actor.parameters(), lr=cfg.lr_actor)
    b, (h, w, c) = cfg.batch_size, image_shape
    gen = torch.Generator(device=device).manual_seed(0)
    obs = torch.randint(0, 256, (b, c, h, w), device=device, dtype=torch.uint8, generator=gen)
    nxt = torch.randint(0, 256, (b, c, h, w), device=device, dtype=torch.uint8, generator=gen)
    act = torch.rand((b, action_size), device=device, generator=gen) * 2 - 1
    rew = torch.rand((b,), device=device, generator=gen)
    disc = torch.ones((b,), device=device)
    pairs = [(t_enc, enc), (t_critic, critic), (t_actor, actor)]

    def update():
        with torch.no_grad():
            phi_n = t_enc(nxt)
            q_n = t_critic(torch.cat([phi_n, t_actor(phi_n)], -1))[:, 0]
            y = rew + cfg.gamma * disc * q_n
        phi = enc(obs)
        q = critic(torch.cat([phi, act], -1))[:, 0]
        l_critic = ((y - q) ** 2).mean()
        l_rec = ((dec(phi) - obs.float() / 255.0) ** 2).mean()
        opt_c.zero_grad(set_to_none=True)
        (cfg.lambda_rec * l_rec + cfg.lambda_critic * l_critic).backward()
        opt_c.step()
        phi_a = phi.detach()
        l_actor = -critic(torch.cat([phi_a, actor(phi_a)], -1)).mean()
        opt_a.zero_grad(set_to_none=True)
        l_actor.backward()
        opt_a.step()
        with torch.no_grad():
            for tgt, src in pairs:
                for pt, ps in zip(tgt.parameters(), src.parameters(), strict=True):
                    pt.lerp_(ps, cfg.tau)

    def sync():
        if device == "cuda":
            torch.cuda.synchronize()

    for _ in range(updates):
        update()
    sync()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(updates):
            update()
        sync()
        times.append((time.perf_counter() - t0) / updates)
    return float(np.median(times))
