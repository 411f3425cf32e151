"""Phase 1 of docs/method.md written independently in PyTorch, on a data set that slk wrote.

Not part of the test suite (PyTorch is large); it backs the side-by-side in README.md here:

    cargo run --release -p slk-train --example dsk -- --seed 0 --out /tmp/slk-dsk
    python scripts/pytorch_check/dsk.py /tmp/slk-dsk/data_seed0.json --d 2 --seed 0

The model, losses, optimiser and early stopping are the spec's: encoder Linear(4, 32) ReLU
Linear(32, d) sigmoid, decoder Linear(d, 32) ReLU Linear(32, 4), z' = D_A z + D_B u without
bias; 0.1 L1 + 0.75 L2 + 0.75 L3 + 1e-6 ||W||^2 (weight matrices only); Adam lr 2e-3,
betas (0.9, 0.999), eps 1e-8; batch 256; at most 50 epochs; patience 10 on the validation
loss, best weights kept. States are z-scored and inputs divided by their standard deviation,
both fitted on the training split, as slk does. What is PyTorch's own and not slk's: layer
initialisation (nn.Linear defaults, also for D_A and D_B), the shuffling, and float32 kernels.
`--reduction sum` takes each loss term as docs/method.md writes it (squared norm per sample, mean
over samples, as slk); `mean` is F.mse_loss's mean over every entry.
"""

import argparse
import json

import numpy as np
import torch


def load(path: str):
    data = json.load(open(path))

    def split(name):
        xs = [np.asarray(t["states"], dtype=np.float64) for t in data[name]]
        us = [np.asarray(t["inputs"], dtype=np.float64).reshape(-1, 1) for t in data[name]]
        return xs, us

    return split("train"), split("validation"), split("test")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("--d", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reduction", choices=["sum", "mean"], default="sum")
    args = ap.parse_args()
    torch.set_num_threads(1)
    (xtr, utr), (xva, uva), (xte, ute) = load(args.data)
    mean, std = np.concatenate(xtr).mean(0), np.concatenate(xtr).std(0)
    u_scale = np.concatenate(utr).std(0)

    def pairs(xs, us):
        x0 = np.concatenate([x[:-1] for x in xs])
        x1 = np.concatenate([x[1:] for x in xs])
        u = np.concatenate(us)
        f = lambda a: torch.tensor(a, dtype=torch.float32)  # noqa: E731
        return f((x0 - mean) / std), f(u / u_scale), f((x1 - mean) / std)

    train, val, test = pairs(xtr, utr), pairs(xva, uva), pairs(xte, ute)
    torch.manual_seed(args.seed)
    d = args.d
    nn = torch.nn
    enc = nn.Sequential(nn.Linear(4, 32), nn.ReLU(), nn.Linear(32, d), nn.Sigmoid())
    dec = nn.Sequential(nn.Linear(d, 32), nn.ReLU(), nn.Linear(32, 4))
    d_a, d_b = nn.Linear(d, d, bias=False), nn.Linear(1, d, bias=False)
    modules = [enc, dec, d_a, d_b]
    params = [p for m in modules for p in m.parameters()]
    weights = [p for m in modules for n, p in m.named_parameters() if n.endswith("weight")]
    opt = torch.optim.Adam(params, lr=2e-3, betas=(0.9, 0.999), eps=1e-8)

    def err(a, b):
        sq = (a - b) ** 2
        return sq.sum(1).mean() if args.reduction == "sum" else sq.mean()

    def loss(x0, u, x1):
        z0 = enc(x0)
        z1 = d_a(z0) + d_b(u)
        terms = 0.1 * err(dec(z0), x0) + 0.75 * err(z1, enc(x1)) + 0.75 * err(dec(z1), x1)
        return terms + 1e-6 * sum((w**2).sum() for w in weights)

    gen = torch.Generator().manual_seed(args.seed)
    n = train[0].shape[0]
    best, best_epoch, best_state, epoch = float("inf"), 0, None, 0
    for epoch in range(50):
        order = torch.randperm(n, generator=gen)
        for i in range(0, n, 256):
            idx = order[i : i + 256]
            opt.zero_grad()
            loss(*(t[idx] for t in train)).backward()
            opt.step()
        with torch.no_grad():
            v = loss(*val).item()
        if v < best:
            best, best_epoch, best_state = v, epoch, [p.detach().clone() for p in params]
        elif epoch - best_epoch >= 10:
            break
    with torch.no_grad():
        for p, s in zip(params, best_state):
            p.copy_(s)
        x0, u, x1 = test
        pred = dec(d_a(enc(x0)) + d_b(u)).numpy().astype(np.float64) * std + mean
    truth = x1.numpy().astype(np.float64) * std + mean
    states = np.concatenate(xte)
    span = np.linalg.norm(states.max(0) - states.min(0))
    nrmse = 100 * np.sqrt(np.mean(np.sum((pred - truth) ** 2, 1))) / span
    print(f"d={d} seed={args.seed} reduction={args.reduction} epochs={epoch + 1} "
          f"best_epoch={best_epoch} one_step_nrmse={nrmse:.3f}%")


if __name__ == "__main__":
    main()
