"""CPU speed of the same Triple Plane network in PyTorch eager mode, measured in the same run as
`btf bench` on the same machine and thread count (the issue's comparison).

Usage (from the repository root):
    python3 -m venv target/torchenv && target/torchenv/bin/pip install torch numpy
    target/torchenv/bin/python benches/pytorch_compare.py [--threads 2] [--batch 65536]

Both sides compute the full query: Rusinkiewicz (h, d) of (view, light), concentric-map plane
coordinates, three bilinear plane fetches (8 channels each; f_U wraps, f_H/f_D clamp), and the
MLP 24 -> 32 -> 32 -> 32 -> 3 with ReLU after every layer. Training is one step of L1 loss,
backward, and Adam over planes and MLP. `--parallax` times both sides with the parallax offset
(`btf train --parallax`): channel 0 of f_U as a height (32 texels per unit, clamped to +-32),
f_U fetched again at the position it moves along the view. Prints one JSON object with both
sides' figures.
"""
import argparse
import json
import math
import subprocess
import time

import torch
import torch.nn.functional as F


def concentric_inverse(x, y):
    r = torch.sqrt(x * x + y * y).clamp(max=1.0)
    phi = torch.atan2(y, x)
    phi = torch.where(phi < -math.pi / 4, phi + 2 * math.pi, phi)
    q = math.pi / 4
    a = torch.where(phi < q, r, torch.where(phi < 3 * q, -(phi - math.pi / 2) * r / q,
                    torch.where(phi < 5 * q, -r, -(phi - 3 * math.pi / 2) * (-r) / q)))
    b = torch.where(phi < q, phi * r / q, torch.where(phi < 3 * q, r,
                    torch.where(phi < 5 * q, (phi - math.pi) * (-r) / q, -r)))
    return a, b


def half_diff(view, light):
    h = F.normalize(view + light, dim=1)
    st = torch.sqrt(h[:, 0] ** 2 + h[:, 1] ** 2)
    ct = h[:, 2]
    # Within rounding of the pole phi_h is the light's azimuth, as in btf-core.
    pole = st < 1e-4
    sl = torch.sqrt(light[:, 0] ** 2 + light[:, 1] ** 2).clamp(min=1e-12)
    cp = torch.where(pole, light[:, 0] / sl, h[:, 0] / st.clamp(min=1e-12))
    sp = torch.where(pole, light[:, 1] / sl, h[:, 1] / st.clamp(min=1e-12))
    tx = light[:, 0] * cp + light[:, 1] * sp
    ty = -light[:, 0] * sp + light[:, 1] * cp
    tz = light[:, 2]
    d = torch.stack([tx * ct - tz * st, ty, tz * ct + tx * st], dim=1)
    return h, d


class TriplePlane(torch.nn.Module):
    def __init__(self, size=64, res=32, c=8, parallax=False):
        super().__init__()
        self.size, self.parallax = size, parallax
        self.pu = torch.nn.Parameter(0.1 * torch.randn(1, c, size, size))
        self.ph = torch.nn.Parameter(0.1 * torch.randn(1, c, res, res))
        self.pd = torch.nn.Parameter(0.1 * torch.randn(1, c, res, res))
        self.mlp = torch.nn.Sequential(torch.nn.Linear(3 * c, 32), torch.nn.ReLU(), torch.nn.Linear(32, 32),
                                       torch.nn.ReLU(), torch.nn.Linear(32, 32), torch.nn.ReLU(),
                                       torch.nn.Linear(32, 3), torch.nn.ReLU())

    @staticmethod
    def fetch(plane, uv, mode):
        g = (uv * 2 - 1).view(1, -1, 1, 2)
        if mode == "wrap":
            g = torch.remainder(g + 1, 2) - 1
        return F.grid_sample(plane, g, mode="bilinear", padding_mode="border", align_corners=False)[0, :, :, 0].t()

    def forward(self, uv, view, light):
        h, d = half_diff(view, light)
        ha, hb = concentric_inverse(h[:, 0], h[:, 1])
        da, db = concentric_inverse(d[:, 0], d[:, 1])
        fu = self.fetch(self.pu, uv, "wrap")
        if self.parallax:
            slope = 32.0 * view[:, :2] / view[:, 2:].clamp(min=0.25)
            fu = self.fetch(self.pu, uv + fu[:, :1].clamp(-32, 32) * slope / self.size, "wrap")
        fh = self.fetch(self.ph, torch.stack([(ha + 1) / 2, (hb + 1) / 2], 1), "clamp")
        fd = self.fetch(self.pd, torch.stack([(da + 1) / 2, (db + 1) / 2], 1), "clamp")
        return self.mlp(torch.cat([fu, fh, fd], 1))


def random_dirs(n):
    t = torch.rand(n) * 1.3
    p = torch.rand(n) * 2 * math.pi
    return torch.stack([torch.sin(t) * torch.cos(p), torch.sin(t) * torch.sin(p), torch.cos(t)], 1)


def best_of(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=65536)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--parallax", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    m = TriplePlane(parallax=a.parallax)
    n = a.batch
    uv, view, light = torch.rand(n, 2), random_dirs(n), random_dirs(n)
    target = torch.rand(n, 3)
    with torch.no_grad():
        for _ in range(3):  # warm-up: allocator, thread pool, kernel selection
            m(uv, view, light)
        inf = best_of(lambda: m(uv, view, light), a.repeat)
    opt = torch.optim.Adam(m.parameters(), lr=1e-3)

    def step():
        opt.zero_grad(set_to_none=True)
        loss = (m(uv, view, light) - target).abs().mean()
        loss.backward()
        opt.step()

    for _ in range(3):
        step()
    tr = best_of(step, a.repeat)
    ours = json.loads(subprocess.run(["target/release/btf", "bench", "--json", "--queries", str(n), "--batch", str(n),
                                      "--repeat", str(a.repeat)] + (["--parallax"] if a.parallax else []),
                                     check=True, capture_output=True, text=True).stdout)
    print(json.dumps({
        "pytorch": {"version": torch.__version__, "threads": torch.get_num_threads(), "batch": n,
                    "parallax": a.parallax,
                    "inference_queries_per_s": n / inf, "training_samples_per_s": n / tr},
        "btf": ours,
        "ratio_inference": ours["inference"]["queries_per_s"] / (n / inf),
        "ratio_training": ours["training"]["samples_per_s"] / (n / tr),
    }, indent=2))


if __name__ == "__main__":
    main()
