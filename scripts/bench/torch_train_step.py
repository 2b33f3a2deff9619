#!/usr/bin/env python3
"""The official SALAD code's training step on the CPU, one shape per call.

usage: SALAD_SRC=<official repo checkout> python torch_train_step.py SHAPE [STEPS] [THREADS]
SHAPE: small-49, small-16, paper-49, paper-16 (denoiser: forward + v-prediction MSE +
backward + AdamW, batch 32, latents [32, T, 7, 32]; CLIP replaced by random
[32, 77, 512] features of which 12 valid, as shared/perf/torch_train_bench.py) or vae
(the official VAETrainer.train_forward loss at batch 64 of 64-frame windows, backward,
AdamW). Prints `RESULT SHAPE seconds peak_MB`: the median step after two warm-ups and
the process's peak resident memory. Called by crate/benches/train_step.rs --torch.
"""
import os, resource, sys, time, types
import torch

sys.path.insert(0, os.environ["SALAD_SRC"])
shape = sys.argv[1]
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 7
torch.set_num_threads(int(sys.argv[3]) if len(sys.argv) > 3 else 2)
torch.manual_seed(0)
fake = types.ModuleType("transformers")
fake.AutoModel = fake.AutoTokenizer = fake.CLIPModel = object
fake.utils = types.ModuleType("transformers.utils")
fake.utils.move_cache = lambda: None
sys.modules["transformers"] = fake
sys.modules["transformers.utils"] = fake.utils


def denoiser_step(preset, T):
    import models.denoiser.clip as clipmod

    class FakeClip(torch.nn.Module):
        def __init__(self, opt):
            super().__init__()

        def encode_text(self, text):
            b = len(text)
            g = torch.Generator().manual_seed(0)
            emb = torch.randn(b, 77, 512, generator=g)
            mask = torch.zeros(b, 77, dtype=torch.bool)
            mask[:, :12] = True
            return emb, mask, torch.full((b,), 11)

    clipmod.FrozenCLIPTextEncoder = FakeClip
    import models.denoiser.model as dm
    dm.FrozenCLIPTextEncoder = FakeClip
    d, h, ff = {"paper": (256, 8, 1024), "small": (64, 4, 256)}[preset]
    opt = types.SimpleNamespace(latent_dim=d, n_heads=h, n_layers=5, kernel_size=3, ff_dim=ff,
                                norm="layer", activation="gelu", dropout=0.1, clip_version="ViT-B/32",
                                dataset_name="t2m", joints_num=22)
    net = dm.Denoiser(opt, 32).train()
    optim = torch.optim.AdamW(list(net.parameters_without_clip()), lr=1e-4)
    B = 32
    x, target = torch.randn(B, T, 7, 32), torch.randn(B, T, 7, 32)
    t = torch.randint(0, 1000, (B,))
    mask = torch.ones(B, T, dtype=torch.bool)

    def step():
        optim.zero_grad()
        pred = net(x, t, ["a person walks"] * B, len_mask=mask)
        pred = pred[0] if isinstance(pred, tuple) else pred
        torch.nn.functional.mse_loss(pred, target).backward()
        optim.step()
    return step


def vae_step():
    from models.vae.model import VAE
    from utils.paramUtil import t2m_kinematic_chain
    opt = types.SimpleNamespace(latent_dim=32, kernel_size=3, n_layers=2, n_extra_layers=1, norm="none",
                                activation="gelu", dropout=0.1, dataset_name="t2m", joints_num=22,
                                pose_dim=263, contact_joints=[7, 10, 8, 11], kinematic_chain=t2m_kinematic_chain)
    vae = VAE(opt).train()
    smooth_l1 = torch.nn.SmoothL1Loss()
    optim = torch.optim.AdamW(vae.parameters(), lr=2e-4, betas=(0.9, 0.99), weight_decay=0.0)
    motion = torch.randn(64, 64, 263)
    split = [4, 63, 126, 66, 4]

    def train_forward(motion):
        # models/vae/trainer.py VAETrainer.train_forward (which imports tensorboard).
        _, ric, _, vel, _ = torch.split(motion, split, dim=-1)
        pred, loss_dict = vae(motion)
        _, pred_ric, _, pred_vel, _ = torch.split(pred, split, dim=-1)
        loss = (smooth_l1(pred, motion) + 0.5 * smooth_l1(pred_vel, vel) + 0.5 * smooth_l1(pred_ric, ric)
                + 0.02 * loss_dict["loss_kl"])
        return loss, loss_dict

    def step():
        optim.zero_grad()
        loss, _ = train_forward(motion)
        loss.backward()
        optim.step()
    return step


if shape == "vae":
    step = vae_step()
else:
    preset, T = shape.split("-")
    step = denoiser_step(preset, int(T))
for _ in range(2):
    step()
ts = []
for _ in range(steps):
    s = time.perf_counter(); step(); ts.append(time.perf_counter() - s)
ts.sort()
peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(f"RESULT {shape} {ts[len(ts) // 2]:.4f} {peak_mb:.0f}", flush=True)
