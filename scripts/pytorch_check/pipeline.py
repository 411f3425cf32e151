"""Phase 1, phase 2 and both baselines of docs/method.md in PyTorch, on data sets slk wrote.

Not part of the test suite (PyTorch is large); it backs the side-by-side in README.md here:

    cargo run --release -p slk-train --example lsk -- --seed 0 --d 2 --preset plateau --logic 0 --out /tmp/slk-lsk
    python scripts/pytorch_check/pipeline.py /tmp/slk-lsk --seed 0 --d 2 --preset plateau

It prints the table the `lsk` example prints for slk: one-step test NRMSE (%) per system of
the reference model unadapted, the proposed model (phase 2 on the first 7 training and 2
validation trajectories of each target), the individual model (phase 1 on the system's whole
data) and the shared model (phase 1 on the pooled data of systems 1–5).

Written from docs/method.md alone: encoder Linear(4, 32) ReLU Linear(32, d) sigmoid, decoder
Linear(d, 32) ReLU Linear(32, 4); z' = L_A D_A z + L_B D_B u (the adapters only in phase 2,
starting at the identity, D_A and D_B frozen there, encoder and decoder fine-tuned); the loss
0.1 L1 + 0.75 L2 + 0.75 L3 (squared norm per sample, mean over samples) + 1e-6 ||W||^2 over
weight matrices; Adam lr 2e-3, batch 256; best validation weights kept. The logic loss L4 is
not written here: run slk with `--logic 0` beside it. Presets:
- `paper`: 50 epochs, patience 10, constant learning rate, no refit, each state scaled by its
  own standard deviation;
- `plateau` (slk's `plateau` preset, its default until the cosine schedule replaced it): 400 epochs, patience 20 on a 0.1 % relative improvement, the learning rate
  halved after 5 flat epochs down to 1e-5, one common state scale (the root of the states'
  mean variance) for d < 4 and each state's own for d = 4 (slk's `auto` without L5), and the
  Koopman refit after the fit (ridge least squares of z_{k+1} on
  (z_k, u_k) over the training transitions, as D_A, D_B in phase 1 and as L_A, L_B in phase 2).
PyTorch's own, not slk's: layer initialisation (nn.Linear defaults; D_A, D_B as nn.Linear's),
the shuffling, float32 kernels.
"""

import argparse
import json
import math

import numpy as np
import torch

nn = torch.nn


def load(path):
    data = json.load(open(path))

    def split(name):
        xs = [np.asarray(t["states"], dtype=np.float64) for t in data[name]]
        us = [np.asarray(t["inputs"], dtype=np.float64).reshape(-1, 1) for t in data[name]]
        return xs, us

    return {s: split(s) for s in ("train", "validation", "test")}


class Norm:
    def __init__(self, train, common, d):
        common = d < 4 if common == "auto" else common
        x = np.concatenate(train[0])
        self.mean = x.mean(0)
        var = x.var(0)
        self.std = np.full(4, math.sqrt(var.mean())) if common else np.sqrt(var)
        self.u_scale = np.concatenate(train[1]).std(0)

    def pairs(self, split):
        xs, us = split
        x0 = np.concatenate([x[:-1] for x in xs])
        x1 = np.concatenate([x[1:] for x in xs])
        u = np.concatenate(us)
        f = lambda a: torch.tensor(a, dtype=torch.float32)  # noqa: E731
        return f((x0 - self.mean) / self.std), f(u / self.u_scale), f((x1 - self.mean) / self.std)


class Net(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.enc = nn.Sequential(nn.Linear(4, 32), nn.ReLU(), nn.Linear(32, d), nn.Sigmoid())
        self.dec = nn.Sequential(nn.Linear(d, 32), nn.ReLU(), nn.Linear(32, 4))
        self.a = nn.Parameter(nn.Linear(d, d, bias=False).weight.detach().clone())
        self.b = nn.Parameter(nn.Linear(1, d, bias=False).weight.detach().clone())
        self.la = nn.Parameter(torch.eye(d), requires_grad=False)
        self.lb = nn.Parameter(torch.eye(d), requires_grad=False)
        self.adapters = False

    def step(self, z, u):
        return z @ (self.la @ self.a).T + u @ (self.lb @ self.b).T

    def weights(self):
        mats = [self.enc[0].weight, self.enc[2].weight, self.dec[0].weight, self.dec[2].weight]
        mats += [self.la, self.lb] if self.adapters else [self.a, self.b]
        return mats

    def loss(self, x0, u, x1):
        z0 = self.enc(x0)
        z1 = self.step(z0, u)
        sq = lambda a, b: ((a - b) ** 2).sum(1).mean()  # noqa: E731
        terms = 0.1 * sq(self.dec(z0), x0) + 0.75 * sq(z1, self.enc(x1)) + 0.75 * sq(self.dec(z1), x1)
        return terms + 1e-6 * sum((w**2).sum() for w in self.weights())

    def adapt(self):
        """Phase 2: adapters at the identity trainable, D_A and D_B frozen."""
        self.adapters = True
        self.a.requires_grad_(False)
        self.b.requires_grad_(False)
        self.la.requires_grad_(True)
        self.lb.requires_grad_(True)


PRESETS = {
    "paper": dict(epochs=50, patience=10, min_delta=0.0, plateau=False, refit=False, common=False),
    # "auto": one common scale when the latent is narrower than the state (d < 4), else per-state
    "plateau": dict(epochs=400, patience=20, min_delta=1e-3, plateau=True, refit=True, common="auto"),
}


def fit(net, train, val, preset, seed):
    p = PRESETS[preset]
    params = [q for q in net.parameters() if q.requires_grad]
    lr = 2e-3
    opt = torch.optim.Adam(params, lr=lr, betas=(0.9, 0.999), eps=1e-8)
    gen = torch.Generator().manual_seed(seed)
    n = train[0].shape[0]
    best, since_best, since_cut, best_state, epochs = math.inf, 0, 0, None, 0
    for epoch in range(p["epochs"]):
        epochs = epoch + 1
        order = torch.randperm(n, generator=gen)
        for i in range(0, n, 256):
            idx = order[i : i + 256]
            opt.zero_grad()
            net.loss(*(t[idx] for t in train)).backward()
            opt.step()
        with torch.no_grad():
            v = net.loss(*val).item()
        if v < best * (1 - p["min_delta"]) or best == math.inf:
            best, since_best, since_cut = v, 0, 0
            best_state = {k: t.detach().clone() for k, t in net.state_dict().items()}
            continue
        since_best += 1
        since_cut += 1
        if since_best >= p["patience"]:
            break
        if p["plateau"] and since_cut >= 5 and lr > 1e-5:
            lr = max(lr * 0.5, 1e-5)
            since_cut = 0
            for g in opt.param_groups:
                g["lr"] = lr
    net.load_state_dict(best_state)
    return epochs


def refit(net, norm, train):
    """Ridge least squares of z_{k+1} on (z_k, u_k) over the training transitions."""
    x0, u, x1 = norm.pairs(train)
    with torch.no_grad():
        z0, z1 = net.enc(x0).double(), net.enc(x1).double()
    u_phys = u.double() * float(norm.u_scale[0])
    phi = torch.cat([z0, u_phys], 1)
    g = phi.T @ phi + 1e-8 * phi.shape[0] * torch.eye(phi.shape[1], dtype=torch.float64)
    theta = torch.linalg.solve(g, phi.T @ z1)  # (d + 1) x d
    d = z0.shape[1]
    a_ls, b_n = theta[:d].T, theta[d:].T * float(norm.u_scale[0])  # z' = A z + B u_n
    with torch.no_grad():
        if not net.adapters:
            net.a.copy_(a_ls.float())
            net.b.copy_(b_n.float())
        else:
            a, b = net.a.double(), net.b.double()
            net.la.copy_((a_ls @ torch.linalg.inv(a)).float())
            lb = net.lb.double()
            lb = lb + (b_n - lb @ b) @ b.T / (b.T @ b)
            net.lb.copy_(lb.float())


def nrmse(net, norm, test):
    x0, u, x1 = norm.pairs(test)
    with torch.no_grad():
        pred = net.dec(net.step(net.enc(x0), u)).numpy().astype(np.float64) * norm.std + norm.mean
    truth = x1.numpy().astype(np.float64) * norm.std + norm.mean
    states = np.concatenate(test[0])
    span = np.linalg.norm(states.max(0) - states.min(0))
    return 100 * np.sqrt(np.mean(np.sum((pred - truth) ** 2, 1))) / span


def phase1(d, seed, preset, train, val, test):
    """The fit, and the test NRMSE of its test split before the refit (None without one)."""
    torch.manual_seed(seed)
    norm = Norm(train, PRESETS[preset]["common"], d)
    net = Net(d)
    fit(net, norm.pairs(train), norm.pairs(val), preset, seed)
    before = None
    if PRESETS[preset]["refit"]:
        before = nrmse(net, norm, test)
        refit(net, norm, train)
    return net, norm, before


def cell(after, before):
    return f"{after:.3f}" if before is None else f"{after:.3f} ({before:.3f})"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", help="folder the lsk example wrote with --out")
    ap.add_argument("--d", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", choices=sorted(PRESETS), default="plateau")
    args = ap.parse_args()
    torch.set_num_threads(1)
    sets = [load(f"{args.dir}/sys{k}_seed{args.seed}.json") for k in range(1, 6)]
    d, seed, preset = args.d, args.seed, args.preset
    ref, ref_norm, _ = phase1(d, seed, preset, sets[0]["train"], sets[0]["validation"], sets[0]["test"])
    pool = lambda name: tuple(sum((s[name][i] for s in sets), []) for i in range(2))  # noqa: E731
    shared, shared_norm, _ = phase1(d, seed, preset, pool("train"), pool("validation"), sets[0]["test"])
    print(f"d = {d}, seed {seed}, preset {preset}, PyTorch {torch.__version__}; one-step NRMSE (%)")
    print("(in brackets: the same fit before its Koopman refit)\n")
    print("| system | reference, unadapted | proposed (10 %) | individual (100 %) | shared |")
    print("|---|---|---|---|---|")
    for k, s in enumerate(sets):
        unadapted = nrmse(ref, ref_norm, s["test"])
        proposed_before = None
        if k == 0:
            proposed = unadapted
        else:
            small = {"train": tuple(a[:7] for a in s["train"]), "validation": tuple(a[:2] for a in s["validation"])}
            net = Net(d)
            net.load_state_dict(ref.state_dict())
            net.adapt()
            norm = Norm(small["train"], PRESETS[preset]["common"], d)
            fit(net, norm.pairs(small["train"]), norm.pairs(small["validation"]), preset, seed + 2)
            if PRESETS[preset]["refit"]:
                proposed_before = nrmse(net, norm, s["test"])
                refit(net, norm, small["train"])
            proposed = nrmse(net, norm, s["test"])
        individual, ind_norm, ind_before = phase1(d, seed, preset, s["train"], s["validation"], s["test"])
        row = [
            cell(unadapted, None),
            cell(proposed, proposed_before),
            cell(nrmse(individual, ind_norm, s["test"]), ind_before),
            cell(nrmse(shared, shared_norm, s["test"]), None),
        ]
        print(f"| {k + 1} | " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
