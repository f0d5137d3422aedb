"""Training configuration: dataclasses, YAML loading, ``--set key=value`` overrides, unknown keys rejected.

The dataclass defaults are the paper's settings (PSMNet-scale training: batch 8, 256x512 crops, lr 1e-4,
lambda ramp over 10k steps). :func:`embedded_default` is the small CPU job that ``pseudostereo train`` runs
with no arguments (synthetic scenes, the tiny model, preset g). ``configs/*.yaml`` hold the paper's dataset
settings; a YAML file only lists what differs from the defaults.

Every option of the framework is documented in docs/method.md with our default and the reason for it.
"""
from __future__ import annotations

import copy
import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Union

import yaml

__all__ = [
    "ModelConfig",
    "DataConfig",
    "FrameworkConfig",
    "LossConfig",
    "OptimConfig",
    "TrainConfig",
    "EvalConfig",
    "Config",
    "ConfigError",
    "PRESETS",
    "from_dict",
    "to_dict",
    "load_config",
    "apply_overrides",
    "embedded_default",
    "resolve",
]


class ConfigError(ValueError):
    """A configuration error: unknown key, wrong type, bad value. The message names the key."""


@dataclass
class ModelConfig:
    name: str = "psmnet"  # any name of pseudostereo.models.list_models()
    kwargs: dict = field(default_factory=dict)  # forwarded to create_model(name, **kwargs)


@dataclass
class DataConfig:
    name: str = "synthetic"  # build_dataset name: kitti2012, kitti2015, sceneflow, spring, middlebury, folder, synthetic
    root: Optional[str] = None  # dataset root (None: the dataset's default / environment variable)
    split: str = "training"
    kwargs: dict = field(default_factory=dict)  # forwarded to build_dataset
    crop: list = field(default_factory=lambda: [256, 512])  # training crop [h, w]
    margin: int = 128  # wide-crop extension to the right for wide generation (px)
    flip_p: float = 0.5  # stereo flip (mirror both views and swap), per sample
    color_aug: bool = True  # brightness/contrast on network inputs only
    workers: int = 2  # DataLoader worker processes


@dataclass
class FrameworkConfig:
    # Paper Table 3 preset (a..g); the four switches below default to the preset's (None = from preset).
    preset: str = "g"
    pseudo_right: Optional[bool] = None  # PS: R branch trains on (I^R, P^R)
    pseudo_left: Optional[bool] = None  # FPS: L branch trains on (I^L, P^L) instead of (I^L, I^R)
    occlusion_mask: Optional[bool] = None  # Occ: mask the photometric loss with the render-based estimate
    refined_generation: Optional[bool] = None  # RG: hole filling + wide generation
    p_right: Optional[float] = None  # probability of the R branch (0 for a/b, 0.5 otherwise)
    branch_per: str = "batch"  # "batch" (one coin per batch and rank) or "sample"
    real_pairs_steps: int = 500  # first steps train on real pairs only (the authors' code: 500)
    generation_bn: str = "eval"  # BatchNorm during the no-grad generation pass: "eval" (frozen) or "train"
    fill_iters: int = 4  # hole-filling passes with refined generation
    occlusion_test: str = "tolerant"  # "strict" or "tolerant" (see pseudostereo.occlusion)
    occlusion_tau: float = 1.0  # px, tolerant test
    occlusion_erode: bool = True  # 3x3 erosion of the keep mask (authors' code)


@dataclass
class LossConfig:
    alpha: float = 0.85  # SSIM weight in pe
    smooth_start: float = 0.001  # lambda at step 0
    smooth_end: float = 0.5  # lambda after the ramp
    smooth_ramp_steps: int = 10_000
    smooth_ramp: str = "quadratic"  # "quadratic" (authors' code), "linear", "constant"
    output_weights: Optional[list] = None  # weights over a model's train-mode outputs; None = 1 each (authors)
    loss_images: str = "unit"  # photometric loss on [0, 1] images ("unit") or ImageNet-normalised ("imagenet")
    mask_denominator: str = "kept"  # "kept" (mean over kept pixels) or "all" (authors: masked pixels count)
    out_of_image: str = "exclude"  # warped samples outside the other view: "exclude" or "keep" (authors: counted)


@dataclass
class OptimConfig:
    lr: float = 1e-4
    betas: list = field(default_factory=lambda: [0.9, 0.999])
    weight_decay: float = 0.0
    schedule: str = "cosine"  # "cosine" (one half-cosine over the run), "cyclic" (authors), "constant"
    min_lr: float = 5e-5  # floor of the cosine (authors: eta_min 5e-5)
    cycle_steps: int = 2000  # T_max of the cyclic variant (authors: 2000, stepped per iteration)
    grad_clip: Optional[float] = None  # max global gradient norm (None: off)


@dataclass
class TrainConfig:
    steps: int = 20_000
    batch_size: int = 8  # total over all processes
    seed: int = 0
    device: str = "auto"  # "auto" (cuda when present), "cpu", "cuda", "cuda:N"
    amp: str = "auto"  # "auto" (bf16 on CUDA, off on CPU), "bf16", "fp16", "off"
    channels_last: bool = False  # the model's convolution weights in channels_last(_3d) (docs/training.md)
    sync_bn: bool = False  # convert BatchNorm to SyncBatchNorm under DDP
    log_every: int = 20
    image_every: int = 500  # TensorBoard images (0: never)
    ckpt_every: int = 1000  # 0: only the final checkpoint
    max_bad_steps: int = 10  # consecutive non-finite steps before stopping
    deterministic: bool = False  # torch.use_deterministic_algorithms (CPU resume tests)
    threads: int = 0  # torch.set_num_threads on CPU (0: leave as is)


@dataclass
class EvalConfig:
    dataset: Optional[str] = "synthetic"  # dataset with GT for reporting only (None: no evaluation)
    root: Optional[str] = None
    split: str = "training"
    kwargs: dict = field(default_factory=lambda: {"n": 16, "seed": 1_000_003})
    every: int = 0  # periodic evaluation every N steps (0: off); never selects the checkpoint
    before_after: bool = False  # evaluate the untrained model too (the embedded default does)
    max_images: int = 0  # 0: all


@dataclass
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    framework: FrameworkConfig = field(default_factory=FrameworkConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)


# Paper Table 3: (pseudo_right, occlusion_mask, refined_generation, pseudo_left), p_right.
PRESETS: dict[str, dict] = {
    "a": dict(pseudo_right=False, occlusion_mask=False, refined_generation=False, pseudo_left=False, p_right=0.0),
    "b": dict(pseudo_right=False, occlusion_mask=True, refined_generation=False, pseudo_left=False, p_right=0.0),
    "c": dict(pseudo_right=True, occlusion_mask=False, refined_generation=False, pseudo_left=False, p_right=0.5),
    "d": dict(pseudo_right=True, occlusion_mask=True, refined_generation=False, pseudo_left=False, p_right=0.5),
    "e": dict(pseudo_right=True, occlusion_mask=False, refined_generation=False, pseudo_left=True, p_right=0.5),
    "f": dict(pseudo_right=True, occlusion_mask=True, refined_generation=False, pseudo_left=True, p_right=0.5),
    "g": dict(pseudo_right=True, occlusion_mask=True, refined_generation=True, pseudo_left=True, p_right=0.5),
}

_CHOICES = {
    ("framework", "branch_per"): ("batch", "sample"),
    ("framework", "generation_bn"): ("eval", "train"),
    ("framework", "occlusion_test"): ("strict", "tolerant"),
    ("loss", "smooth_ramp"): ("quadratic", "linear", "constant"),
    ("loss", "loss_images"): ("unit", "imagenet"),
    ("loss", "mask_denominator"): ("kept", "all"),
    ("loss", "out_of_image"): ("exclude", "keep"),
    ("optim", "schedule"): ("cosine", "cyclic", "constant"),
    ("train", "amp"): ("auto", "bf16", "fp16", "off"),
}


def embedded_default() -> Config:
    """The job of ``pseudostereo train`` with no arguments: tiny model, synthetic scenes, preset g, CPU.

    Tuned to learn within about 5 minutes on a 2-core CPU (docs/training.md has the measurement).
    """
    c = Config()
    # 64 x 128 scenes have disparities up to 32 px (W / 4); the tiny model's range matches them.
    c.model = ModelConfig(name="tiny", kwargs={"max_disp": 32})
    c.data = DataConfig(name="synthetic", kwargs={"n": 4000, "seed": 0, "size": [64, 128]}, crop=[48, 96],
                        margin=32, workers=1)
    c.framework.real_pairs_steps = 200  # a quarter of the run: pseudo views need a generator that matches
    c.loss.smooth_ramp_steps = 400
    c.loss.smooth_end = 0.1
    c.optim = OptimConfig(lr=1e-3, min_lr=1e-4)
    # one compute thread + one data worker = the two cores of a small machine; two OpenMP threads on a
    # loaded machine wait for each other at every op (measured: 20x slower with other jobs running)
    c.train = TrainConfig(steps=700, batch_size=8, device="auto", log_every=50, image_every=200, ckpt_every=350,
                          threads=1)
    c.eval = EvalConfig(dataset="synthetic", kwargs={"n": 16, "seed": 1_000_003, "size": [64, 128]}, before_after=True)
    return c


# ----------------------------------------------------------------------------------------------------------
# dict <-> dataclass, with type checks


def to_dict(cfg) -> dict:
    """Plain nested dict (YAML/JSON/torch.save friendly) of a config dataclass."""
    return copy.deepcopy(dataclasses.asdict(cfg))


def _type_ok(value: Any, tp: Any) -> tuple[bool, Any]:
    """Check (and lightly coerce: int -> float, tuple -> list) ``value`` against annotation ``tp``."""
    origin = typing.get_origin(tp)
    if origin is Union or (hasattr(types, "UnionType") and isinstance(tp, types.UnionType)):
        for arg in typing.get_args(tp):
            ok, v = _type_ok(value, arg)
            if ok:
                return True, v
        return False, value
    if tp is type(None):
        return value is None, value
    if tp is bool:
        return isinstance(value, bool), value
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return True, float(value)
        if isinstance(value, str):  # PyYAML reads "1e-4" (no dot) as a string
            try:
                return True, float(value)
            except ValueError:
                return False, value
        return False, value
    if tp is str:
        return isinstance(value, str), value
    if tp is list or origin is list:
        if isinstance(value, (list, tuple)):
            return True, list(value)
        return False, value
    if tp is dict or origin is dict:
        return isinstance(value, dict), value
    return True, value


def from_dict(cls, data: dict, prefix: str = ""):
    """Build dataclass ``cls`` from a (partial) nested dict; unknown keys and wrong types raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"config section '{prefix or '<root>'}' must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        where = f" in section '{prefix[:-1]}'" if prefix else ""
        raise ConfigError(f"unknown config key '{prefix}{unknown[0]}'{where} (known keys: {', '.join(sorted(names))})")
    obj = cls()
    for key, value in data.items():
        tp = hints[key]
        if dataclasses.is_dataclass(tp):
            setattr(obj, key, from_dict(tp, value, f"{prefix}{key}."))
            continue
        ok, v = _type_ok(value, tp)
        if not ok:
            raise ConfigError(f"config key '{prefix}{key}' expects {_type_name(tp)}, got {value!r}")
        setattr(obj, key, copy.deepcopy(v))
    return obj


def _type_name(tp) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _merge(base: dict, upd: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in upd.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k not in ("kwargs",):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def apply_overrides(cfg: Config, overrides: list[str] | None) -> Config:
    """Apply ``key.sub=value`` strings (value parsed as YAML: ``3``, ``1e-4``, ``true``, ``[1, 2]``, ``null``).

    ``model.kwargs.max_disp=64`` sets one entry of a kwargs dict.
    """
    data = to_dict(cfg)
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, raw = item.split("=", 1)
        key = key.strip()
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {key}: cannot parse value {raw!r}: {exc}") from None
        if raw.strip() and value is None and raw.strip() not in ("null", "~", "None"):
            value = raw
        if raw.strip() == "None":
            value = None
        parts = key.split(".")
        node = data
        for i, p in enumerate(parts[:-1]):
            if not isinstance(node, dict) or p not in node:
                raise ConfigError(f"unknown config key '{'.'.join(parts[: i + 1])}' in --set {item!r}")
            node = node[p]
        if not isinstance(node, dict):
            raise ConfigError(f"config key '{'.'.join(parts[:-1])}' is not a section (--set {item!r})")
        is_kwargs = len(parts) >= 2 and parts[-2] == "kwargs"
        if parts[-1] not in node and not is_kwargs:
            raise ConfigError(f"unknown config key '{key}' (known in this section: {', '.join(sorted(node))})")
        node[parts[-1]] = value
    return validate(from_dict(Config, data))


def validate(cfg: Config) -> Config:
    """Value checks that types alone cannot express; raise ConfigError naming the key."""
    for (sec, key), choices in _CHOICES.items():
        v = getattr(getattr(cfg, sec), key)
        if v not in choices:
            raise ConfigError(f"config key '{sec}.{key}' must be one of {choices}, got {v!r}")
    if cfg.framework.preset not in PRESETS:
        raise ConfigError(f"unknown preset {cfg.framework.preset!r} (framework.preset must be one of {', '.join(PRESETS)})")
    if len(cfg.data.crop) != 2 or not all(isinstance(x, int) and x > 0 for x in cfg.data.crop):
        raise ConfigError(f"config key 'data.crop' must be [h, w] positive ints, got {cfg.data.crop!r}")
    if cfg.data.margin < 0:
        raise ConfigError(f"config key 'data.margin' must be >= 0, got {cfg.data.margin}")
    p = cfg.framework.p_right
    if p is not None and not 0.0 <= p <= 1.0:
        raise ConfigError(f"config key 'framework.p_right' must be in [0, 1], got {p}")
    if cfg.train.steps < 0 or cfg.train.batch_size < 1:
        raise ConfigError("config keys 'train.steps' >= 0 and 'train.batch_size' >= 1 are required")
    if cfg.optim.lr <= 0:
        raise ConfigError(f"config key 'optim.lr' must be > 0, got {cfg.optim.lr}")
    if len(cfg.optim.betas) != 2:
        raise ConfigError(f"config key 'optim.betas' must have two values, got {cfg.optim.betas!r}")
    if cfg.loss.output_weights is not None and not all(isinstance(w, (int, float)) for w in cfg.loss.output_weights):
        raise ConfigError(f"config key 'loss.output_weights' must be a list of numbers, got {cfg.loss.output_weights!r}")
    return cfg


def resolve(cfg: Config) -> Config:
    """Copy of ``cfg`` with the preset's switches filled in (explicit values win over the preset)."""
    cfg = copy.deepcopy(validate(cfg))
    preset = PRESETS[cfg.framework.preset]
    for k, v in preset.items():
        if getattr(cfg.framework, k) is None:
            setattr(cfg.framework, k, v)
    fw = cfg.framework
    if fw.p_right > 0 and not fw.pseudo_right:
        # A real R branch would need the flip-swap on the inputs; the paper's configurations never use it.
        raise ConfigError("framework.p_right > 0 needs framework.pseudo_right = true (the R branch trains on (I^R, P^R))")
    return cfg


def load_config(path: str | Path | None = None, overrides: list[str] | None = None, base: Config | None = None) -> Config:
    """Defaults (or ``base``), then the YAML file at ``path`` (partial, strict), then ``--set`` overrides."""
    cfg = base if base is not None else Config()
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"config file not found: {path}")
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"config file {path} is not valid YAML: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"config file {path} must hold a mapping at the top level")
        try:
            cfg = from_dict(Config, _merge(to_dict(cfg), data))
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    return apply_overrides(cfg, overrides)


def save_yaml(cfg: Config, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
