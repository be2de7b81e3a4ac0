"""DL vs VQ weight-sharing codebooks on the pretrained MTCNN O-Net and R-Net and the digits net.

Part 1, weight error.  For every Conv2d / Linear layer whose input channels N are divisible by
a subspace dimension N' in {4, 8} (the others are listed as skipped), at each target rho:
the relative error ||W - W_hat||_F / ||W||_F of VQ at its best N', of DL at its best
(N', c, alpha) with c in {2, 4}, alpha in {1, 2, 3} (combinations that select_parameters
refuses with ConfigError are skipped), and the ratio DL / VQ.  The achieved acceleration
(eq. 13 after integer rounding) is printed beside each.

Part 2, output fidelity.  The 43 boxes of dlib_faces training.xml + testing.xml are cropped,
resized to 48x48 RGB ("area" interpolation), scaled as facenet-pytorch does ((x - 127.5) / 128,
channels R, G, B, no H/W transpose -- the order that gives the original O-Net face
probabilities near 1), and fed to the original O-Net and to O-Nets whose conv2-conv4 (and
dense5) are replaced by the VQ / DL codebook layers at rho = 10, each layer with the
configuration that had the lowest weight error in part 1.

    python benchmarks/dl_vs_vq.py                 # rho = 10 (about 3 min on 2 cores)
    python benchmarks/dl_vs_vq.py --rhos 4 10 20  # all three (about 3x longer)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import FACES

from hwcodesign.cnn.codebooks import fit_codebook, select_parameters
from hwcodesign.cnn.layers import CodebookConv2d, CodebookLinear, canonical_weight
from hwcodesign.cnn.zoo import load_mtcnn
from hwcodesign.errors import ConfigError

SUBSPACE_DIMS = (4, 8)
CS = (2, 4)
ALPHAS = (1, 2, 3)
FIDELITY_LAYERS = ("conv2", "conv3", "conv4", "dense5")


def dense_layers(net: nn.Module):
    return [(n, m) for n, m in net.named_modules() if isinstance(m, (nn.Conv2d, nn.Linear))]


def load_net(name: str) -> nn.Module:
    """MTCNN O-Net / R-Net with the shared weights, or the digits net trained (seed 0)."""
    if name == "digits":
        from hwcodesign.cnn.digits import train_digits_net

        return train_digits_net(15, 0)[0]
    return load_mtcnn(name)


def _fit(wc, m, n, ks, method, rho, sub, seed, **kw):
    params = select_parameters(m, n, ks, method, ratio=rho, subspace_dim=sub, **kw)
    book = fit_codebook(wc, params, seed=seed)
    err = float(np.linalg.norm(wc - book.reconstruct()) / np.linalg.norm(wc))
    return err, params


def best_configs(layer: nn.Module, rho: float, seed: int = 0):
    """(best VQ, best DL), each ``(rel_err, params, config dict)`` or None; plus notes."""
    wc = canonical_weight(layer)
    n, kh, kw, m = wc.shape
    vq = dl = None
    notes = []
    for sub in SUBSPACE_DIMS:
        if n % sub:
            continue
        try:
            err, p = _fit(wc, m, n, (kh, kw), "vq", rho, sub, seed)
            if vq is None or err < vq[0]:
                vq = (err, p, {"subspace_dim": sub})
        except ConfigError as exc:
            notes.append(f"VQ N'={sub}: {exc}")
        for c in CS:
            for alpha in ALPHAS:
                try:
                    err, p = _fit(wc, m, n, (kh, kw), "dl", rho, sub, seed, c=c, alpha=alpha)
                except ConfigError:
                    continue
                if dl is None or err < dl[0]:
                    dl = (err, p, {"subspace_dim": sub, "c": c, "alpha": alpha})
    return vq, dl, notes


_NETS = {}


def _job(net_name, name, rho, seed):
    """One (layer, rho) search, run in a worker process (single-threaded BLAS)."""
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    if net_name not in _NETS:
        _NETS[net_name] = load_net(net_name)
    with threadpool_limits(1):
        vq, dl, _ = best_configs(_NETS[net_name].get_submodule(name), rho, seed)
    return vq, dl


def weight_error_tables(nets, rhos, seed, workers):
    from concurrent.futures import ProcessPoolExecutor

    jobs = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for rho in rhos:
            for net_name, net in nets.items():
                for name, layer in dense_layers(net):
                    if any(layer.in_features % s == 0 if isinstance(layer, nn.Linear)
                           else layer.in_channels % s == 0 for s in SUBSPACE_DIMS):
                        jobs[(net_name, name, rho)] = pool.submit(_job, net_name, name, rho,
                                                                  seed)
        results = {key: fut.result() for key, fut in jobs.items()}
    best = {}  # (net, layer, rho) -> (vq, dl)
    for rho in rhos:
        print(f"\n=== relative weight error ||W - W_hat|| / ||W||, target rho = {rho:g} ===")
        print(f"{'layer':<15} {'shape MxNxP':<14} {'VQ err':>7} {'VQ cfg':<8} {'rho_vq':>6} "
              f"{'DL err':>7} {'DL cfg':<14} {'rho_dl':>6} {'DL/VQ':>6}")
        ratios, conv_ratios = [], []
        skipped = []
        for net_name, net in nets.items():
            for name, layer in dense_layers(net):
                wc = canonical_weight(layer)
                n, kh, kw, m = wc.shape
                tag = f"{net_name}.{name}"
                shape = f"{m}x{n}x{kh * kw}"
                if all(n % s for s in SUBSPACE_DIMS):
                    skipped.append(f"{tag} ({shape}: N={n} not divisible by 4 or 8)")
                    continue
                vq, dl = results[(net_name, name, rho)]
                best[(net_name, name, rho)] = (vq, dl)
                if vq is None:
                    skipped.append(f"{tag} ({shape}: no valid VQ size)")
                    continue
                vq_cfg = f"N'={vq[2]['subspace_dim']}"
                if dl is None:
                    print(f"{tag:<15} {shape:<14} {vq[0]:7.4f} {vq_cfg:<8} {vq[1].rho:6.2f} "
                          f"{'--':>7} {'no valid c,a':<14} {'':>6} {'--':>6}")
                    skipped.append(f"{tag} (DL: every (N', c, alpha) refused, K_vq={vq[1].k})")
                    continue
                d = dl[2]
                dl_cfg = f"N'={d['subspace_dim']} c={d['c']} a={d['alpha']}"
                ratio = dl[0] / vq[0] if vq[0] > 0 else float("nan")
                ratios.append(ratio)
                if isinstance(layer, nn.Conv2d):
                    conv_ratios.append(ratio)
                print(f"{tag:<15} {shape:<14} {vq[0]:7.4f} {vq_cfg:<8} {vq[1].rho:6.2f} "
                      f"{dl[0]:7.4f} {dl_cfg:<14} {dl[1].rho:6.2f} {ratio:6.3f}")
        if ratios:
            print(f"mean DL/VQ over {len(ratios)} layers: {np.mean(ratios):.3f} "
                  f"(conv layers only, {len(conv_ratios)}: "
                  f"{np.mean(conv_ratios) if conv_ratios else float('nan'):.3f}); "
                  f"layers with DL/VQ <= 0.8: {sum(r <= 0.8 for r in ratios)}/{len(ratios)}")
        for s in skipped:
            print(f"  skipped: {s}")
    return best


# ------------------------------------------------------------------------------- fidelity

def load_face_crops(folder: Path = FACES, size: int = 48) -> torch.Tensor:
    """(43, 3, size, size) float RGB 0..255 crops of the training+testing XML boxes."""
    from hwcodesign.data.images import load_rgb
    from hwcodesign.data.imglab import load_imglab

    samples = []
    for xml in ("training.xml", "testing.xml"):
        samples += load_imglab(folder / xml)
    cache, crops = {}, []
    for smp in samples:
        if smp.image_path not in cache:
            cache[smp.image_path] = load_rgb(smp.image_path)
        img = cache[smp.image_path]
        h, w, _ = img.shape
        left, top, right, bottom = smp.box
        left, top = max(left, 0), max(top, 0)
        right, bottom = min(right, w - 1), min(bottom, h - 1)
        crop = torch.from_numpy(np.ascontiguousarray(img[top:bottom + 1, left:right + 1]))
        crop = crop.permute(2, 0, 1).float()[None]
        crops.append(F.interpolate(crop, size=(size, size), mode="area"))
    return torch.cat(crops)


def normalise(x: torch.Tensor) -> torch.Tensor:
    """facenet-pytorch's fixed_image_standardization."""
    return (x - 127.5) / 128.0


_LAYER_CACHE = {}


def accelerate(net: nn.Module, choice: dict, seed: int = 0) -> nn.Module:
    """A copy of ``net`` with each ``name -> (method, cfg, rho)`` of ``choice`` replaced by the
    codebook layer fitted with that configuration (fits are cached)."""
    import copy

    out = copy.deepcopy(net)
    for name, (method, cfg, rho) in choice.items():
        key = (id(net), name, method, tuple(sorted(cfg.items())), rho, seed)
        if key not in _LAYER_CACHE:
            layer = getattr(net, name)
            cls = CodebookLinear if isinstance(layer, nn.Linear) else CodebookConv2d
            _LAYER_CACHE[key] = cls.from_dense(layer, method, ratio=rho, seed=seed, **cfg)
        setattr(out, name, copy.deepcopy(_LAYER_CACHE[key]))
    return out.eval()


@torch.no_grad()
def fidelity(ref_net, test_net, x):
    reg0, lm0, p0 = ref_net(x)
    reg1, lm1, p1 = test_net(x)
    f0, f1 = p0[:, 1], p1[:, 1]
    return {
        "dp": float((f1 - f0).abs().mean()),
        "dp_max": float((f1 - f0).abs().max()),
        "dreg": float((reg1 - reg0).abs().mean()),
        "dlm": float((lm1 - lm0).abs().mean()),
        "agree": float(((f1 > 0.5) == (f0 > 0.5)).float().mean()),
        "face": float((f1 > 0.5).float().mean()),
        "pmean": float(f1.mean()),
    }


def fidelity_table(onet, best, rho, seed):
    x = normalise(load_face_crops())
    print(f"\n=== O-Net output fidelity on {x.shape[0]} dlib_faces crops (48x48 RGB, "
          f"(x-127.5)/128), rho = {rho:g} ===")
    with torch.no_grad():
        for label, xx in (("RGB", x), ("BGR", x.flip(1)), ("RGB, H/W transposed",
                                                           x.transpose(2, 3))):
            p = onet(xx)[2][:, 1]
            print(f"  original O-Net, {label:<20} mean P(face) = {p.mean():.4f}, "
                  f"P(face) > 0.5: {int((p > 0.5).sum())}/{len(p)}")
    print("  (the RGB, non-transposed order is used below)")
    print(f"{'variant':<24} {'mean|dP|':>9} {'max|dP|':>8} {'mean|dReg|':>10} "
          f"{'mean|dLm|':>9} {'agree':>6} {'faces':>6} {'meanP':>7}")
    base = fidelity(onet, onet, x)
    print(f"{'original':<24} {0:9.4f} {0:8.4f} {0:10.4f} {0:9.4f} {base['agree']:6.3f} "
          f"{base['face']:6.3f} {base['pmean']:7.4f}")
    results = {}
    for method in ("vq", "dl"):
        for layers in (FIDELITY_LAYERS[:3], FIDELITY_LAYERS):
            choice = {}
            for name in layers:
                vq, dl = best[("onet", name, rho)]
                pick = vq if method == "vq" else dl
                choice[name] = (method, pick[2], rho)
            r = fidelity(onet, accelerate(onet, choice, seed), x)
            label = f"{method.upper()} {'conv2-4' if len(layers) == 3 else 'conv2-4+dense5'}"
            results[label] = r
            print(f"{label:<24} {r['dp']:9.4f} {r['dp_max']:8.4f} {r['dreg']:10.4f} "
                  f"{r['dlm']:9.4f} {r['agree']:6.3f} {r['face']:6.3f} {r['pmean']:7.4f}")
    return results


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rhos", type=float, nargs="+", default=[10.0],
                    help="target acceleration ratios (10 is always included); e.g. 4 10 20")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="processes for the weight-error search")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    nets = {name: load_net(name) for name in ("onet", "rnet", "digits")}
    rhos = sorted(set(args.rhos) | {10.0})
    best = weight_error_tables(nets, rhos, args.seed, args.workers)
    t1 = time.perf_counter()
    print(f"\n(weight-error part: {t1 - t0:.1f} s)")
    if (FACES / "training.xml").is_file():
        fidelity_table(nets["onet"], best, 10.0, args.seed)
    else:
        print(f"\nfidelity part skipped: {FACES} not found")
    print(f"\ntotal time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
