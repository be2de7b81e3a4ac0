"""One trial of an exploration: build the variant a configuration names and measure it.

ERT: train (dlib's algorithm) -> optional leaf codebook -> quantize -> emulate bit-exactly on
the validation faces -> estimate latency and resources for the target.  The metrics come from
the same emulator and estimator that ``hwcodesign verify`` uses, and the trial records whether
the estimator's operation counts equal the emulator's counters (cost = counts).  CNN: train the
digits net once per worker, then stage-wise weight sharing with the trial's method and ratios.

Each step's wall time is kept (``timings``, seconds: train, codebook, quantize, predict (float
NME), emulate, estimate) so the benchmark can split a trial.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from ..verify.ert_project import MAC_KEYS
from .schema import CODEBOOK_TUNING_KEYS, trains_from_scratch
from .space import SearchSpace, quant_fields, section


@dataclass
class TrialOutcome:
    """What a trial measured: metrics (plain numbers), step timings and the built artifacts."""

    metrics: dict
    timings: dict
    artifacts: dict = field(default_factory=dict)


class _Clock:
    def __init__(self):
        self.timings: dict[str, float] = {}

    def run(self, step: str, fn, *args, **kwargs):
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            self.timings[step] = self.timings.get(step, 0.0) + time.perf_counter() - start


def mean_nme(pred: np.ndarray, truth: np.ndarray) -> float:
    """Mean outer-eye NME over the faces where it is defined."""
    from ..ert.metrics import nme

    values = nme(pred, truth)
    values = values[np.isfinite(values)]
    if values.size == 0:
        raise ConfigError("no validation face has a defined NME (needs 68-point annotations)")
    return float(values.mean())


def leaf_codebook_spec(config: dict):
    """The trial's ``LeafCodebookSpec``, or None for method ``none``."""
    cb = section(config, "leaf_codebook")
    method = cb.get("method", "none")
    if method == "none":
        return None
    from ..quantize.leaf_codebooks import LeafCodebookSpec

    tuning = {key: cb[key] for key in CODEBOOK_TUNING_KEYS if key in cb}
    if method == "vq":
        return LeafCodebookSpec(method="vq", codewords=int(cb.get("codewords", 256)), **tuning)
    return LeafCodebookSpec(method="dl", atoms=int(cb.get("atoms", 64)),
                            nonzeros=int(cb.get("nonzeros", 2)), **tuning)


def train_options(config: dict, num_threads: int) -> dict:
    """dlib training options of a configuration (``num_threads`` unless the space fixes it)."""
    opts = section(config, "train")
    opts.setdefault("num_threads", num_threads)
    return opts


def check_design(config: dict) -> None:
    """Refuse, before training, an HLS design the model cannot have."""
    from ..ert.trainer import TrainOptions

    hls, train = section(config, "hls"), section(config, "train")
    trees = int(train.get("num_trees_per_cascade_level",
                          TrainOptions().num_trees_per_cascade_level))
    source = "train.num_trees_per_cascade_level"
    if not trains_from_scratch(config.get("pretrained.model")):
        trees = int(config.get("pretrained.trees_per_cascade", 1 << 30))
        source = "pretrained.trees_per_cascade"
    lanes = int(hls.get("trees_in_parallel", 1))
    if lanes > trees:
        raise ConfigError(f"hls.trees_in_parallel = {lanes} is outside its allowed range "
                          f"[1, {trees}] ({source})")
    method = section(config, "leaf_codebook").get("method", "none")
    if method != "none" and hls.get("leaf_storage") == "ddr":
        raise ConfigError(f"hls.leaf_storage = 'ddr' is not available with leaf_codebook.method "
                          f"= {method!r} (codebook memories are on chip): use bram, uram or auto")


def build_fixed(model, config: dict, train_samples, clock: _Clock | None = None):
    """(float model the fixed one approximates, FixedERT, leaf codebook or None)."""
    from ..quantize import QuantSpec, quantize_ert

    clock = clock or _Clock()
    spec = QuantSpec.from_mapping(quant_fields(config), "search space quant")
    cb_spec = leaf_codebook_spec(config)
    if cb_spec is None:
        return model, clock.run("quantize", quantize_ert, model, spec), None
    from ..quantize.leaf_codebooks import compress_leaves

    cb = clock.run("codebook", compress_leaves, model, cb_spec, samples=train_samples)
    fixed = clock.run("quantize", quantize_ert, model, spec, leaf_codebook=cb)
    return cb.float_model(), fixed, cb


def hls_design(config: dict):
    """The trial's :class:`~hwcodesign.cost.HLSDesign` (its ``hls.*`` values)."""
    from ..cost import HLSDesign

    return HLSDesign.from_mapping(section(config, "hls"))


def ert_cost_metrics(fixed, design, target, counters=None) -> tuple[dict, object]:
    """Latency, resources, bytes and operation counts of ``fixed`` on ``target``."""
    from ..cost import ModelDims, Widths, estimate

    est = estimate(ModelDims.of(fixed), Widths.of(fixed.spec), design, target)
    ops = est.operations
    macs = int(sum(ops.get(k, 0) for k in MAC_KEYS))
    metrics = {
        "latency_ms": float(est.latency_ms),
        "faces_per_second": float(est.faces_per_second),
        **{k: int(est.resources[k]) for k in ("bram18", "uram", "dsps", "luts", "ffs")},
        "model_bytes": int(est.model_bytes),
        "macs": macs,
        "ops": macs + int(ops["comparisons"]) + int(ops["leaf_adds"])
        + int(ops.get("code_adds", 0)),
        "leaf_storage": est.leaf_storage,
        "fits_target": bool(est.fits()),
        "max_utilization": float(max((v for v in est.utilization().values()
                                      if np.isfinite(v)), default=0.0)),
    }
    if counters is not None:
        counted = counters.per_face()
        metrics["counts_match"] = all(counted.get(k) == v for k, v in ops.items())
    return metrics, est


def uses_dsm_metrics(space: SearchSpace) -> bool:
    """Whether an objective or a budget of ``space`` is a driver-state figure (then every
    trial measures them on the synthetic split)."""
    from ..dsm.split import METRICS as DSM_METRICS

    names = set(space.objectives) | {b.metric for b in space.budgets}
    return bool(names & set(DSM_METRICS))


class ERTEvaluator:
    """Evaluates ERT configurations of a space; the faces are loaded once, and the synthetic
    DSM split (:mod:`hwcodesign.dsm.split`, built once and cached) when the space asks for a
    DSM figure (``dsm_recipe`` overrides its recipe)."""

    def __init__(self, space: SearchSpace, num_threads: int = 1, faces=None,
                 dsm_recipe: dict | None = None):
        from ..cost import load_target
        from .datasets import load_face_sets

        self.space = space
        self.num_threads = num_threads
        self.target = load_target(space.target)
        if self.target.kind != "fpga":
            raise ConfigError(f"search space target {self.target.name!r} is a "
                              f"{self.target.kind}; ERT exploration estimates an FPGA kernel")
        self.faces = faces if faces is not None else load_face_sets(space.data)
        self._models: dict = {}   # recent float models by their options (insertion order)
        self._loaded: dict = {}   # pretrained models by name
        self._dsm_recipe = dsm_recipe
        self._dsm_split = None
        self.dsm = uses_dsm_metrics(space)

    def dsm_split(self):
        """The synthetic DSM split, loaded on first use (built into the cache if needed)."""
        if self._dsm_split is None:
            from ..dsm.split import load_split
            from .default_data import cache_root

            self._dsm_split = load_split(cache_root(), self._dsm_recipe)
        return self._dsm_split

    def train(self, config: dict, clock: _Clock | None = None):
        """The trial's float model: trained on the training faces, or a cut of a pretrained
        model (``pretrained.*``); the last few are kept, so that trials that differ only in
        quantization or design share one."""
        from ..ert.trainer import ERTTrainer

        clock = clock or _Clock()
        pre = section(config, "pretrained")
        if not trains_from_scratch(pre.get("model")):
            from .pretrained import pretrained_variant

            key = ("pretrained", tuple(sorted(pre.items())))
            make = lambda: pretrained_variant(pre, self.faces.train, self._loaded)  # noqa: E731
        else:
            opts = train_options(config, self.num_threads)
            key = ("train", tuple(sorted(opts.items())))
            trainer = ERTTrainer.from_mapping(opts, "search space train")
            make = lambda: trainer.fit(self.faces.train)  # noqa: E731
        if key not in self._models:
            self._models[key] = clock.run("train", make)
            while len(self._models) > 4:
                self._models.pop(next(iter(self._models)))
        return self._models[key]

    def evaluate(self, config: dict, model=None) -> TrialOutcome:
        """Measure one configuration (``model``: an already trained ERTModel to reuse)."""
        from ..ert import ShapePredictor
        from ..verify.ert_emulator import Counters, emulate, to_pixels

        check_design(config)
        design = hls_design(config)
        clock = _Clock()
        if model is None:
            model = self.train(config, clock)
        float_model, fixed, cb = build_fixed(model, config, self.faces.train, clock)
        pred = clock.run("predict", ShapePredictor(float_model).predict_many, self.faces.items)
        counters = Counters()
        out = clock.run("emulate", emulate, fixed, self.faces.items, counters=counters)
        metrics = {"nme_float": mean_nme(pred, self.faces.truth),
                   "nme_fixed": mean_nme(to_pixels(out, fixed.spec.out_frac), self.faces.truth)}
        cost, est = clock.run("estimate", ert_cost_metrics, fixed, design, self.target, counters)
        metrics.update(cost)
        if self.dsm:
            metrics.update(clock.run("dsm", self.dsm_split().metrics, fixed))
        metrics["validation_faces"] = self.faces.n_validation
        metrics["train_threads"] = int(train_options(config, self.num_threads)["num_threads"])
        return TrialOutcome(metrics, clock.timings,
                            {"model": model, "fixed": fixed, "estimate": est, "codebook": cb,
                             "capacity": dict(est.capacity)})


class CNNEvaluator:
    """Evaluates CNN weight-sharing configurations (the digits net), base model cached."""

    def __init__(self, space: SearchSpace):
        self.space = space
        self._base: dict = {}

    def base_model(self, epochs: int, seed: int):
        key = (epochs, seed)
        if key not in self._base:
            from ..cnn.digits import train_digits_net

            self._base[key] = train_digits_net(epochs, seed)
        return self._base[key]

    @staticmethod
    def compressor(config: dict, checkpoint_dir=None):
        """The StagewiseCompressor a configuration names."""
        from ..cnn.stagewise import StagewiseCompressor

        cnn = section(config, "cnn")
        ratios = {k[len("ratio."):]: float(v) for k, v in cnn.items() if k.startswith("ratio.")}
        ratio = ratios if ratios else float(cnn["ratio"])
        if ratios and "ratio" in cnn:
            ratio = {"*": float(cnn["ratio"]), **ratios}
        extra = {}
        if cnn["method"] == "dl":
            extra = {"c": cnn.get("c"), "alpha": None if cnn.get("alpha") is None
                     else int(cnn["alpha"])}
        return StagewiseCompressor(cnn["method"], ratio,
                                   subspace_dim=int(cnn.get("subspace_dim", 8)),
                                   finetune_epochs=int(cnn.get("finetune_epochs", 1)),
                                   lr=float(cnn.get("lr", 1e-3)), seed=int(cnn.get("seed", 0)),
                                   checkpoint_dir=checkpoint_dir, progress=False, **extra)

    def evaluate(self, config: dict, checkpoint_dir=None) -> TrialOutcome:
        from ..cnn.digits import digits_loaders, evaluate

        cnn = section(config, "cnn")
        clock = _Clock()
        epochs, seed = int(cnn.get("train_epochs", 15)), int(cnn.get("seed", 0))
        base, _ = clock.run("train", self.base_model, epochs, seed)
        model = copy.deepcopy(base)
        comp = self.compressor(config, checkpoint_dir)
        train_loader, test_loader = digits_loaders(seed=seed)
        report = clock.run("compress", comp.run, model, None, train_loader,
                           lambda m: evaluate(m, test_loader))
        final = report.final
        size = sum(t.numel() * t.element_size() for t in model.state_dict().values())
        metrics = {"accuracy": float(final.accuracy), "error": 1.0 - float(final.accuracy),
                   "macs": int(final.macs), "acceleration": float(final.acceleration),
                   "model_bytes": int(size), "original_accuracy": float(report.original.accuracy)}
        return TrialOutcome(metrics, clock.timings, {"model": model, "report": report})


def make_evaluator(space: SearchSpace, num_threads: int = 1):
    """The evaluator for the space's kind."""
    return ERTEvaluator(space, num_threads) if space.kind == "ert" else CNNEvaluator(space)
