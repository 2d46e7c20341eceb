"""ViT embedders: PMF's fine-tuned DINO ViT-S/16 (``pmf``) and DINO's backbones (``dino``).

Both are timm ``VisionTransformer`` models built here with random weights
(never downloaded) and filled from a local checkpoint file:

- ``pmf``: PMF's released ProtoNet checkpoints (Hu et al., CVPR 2022, e.g.
  ``md_full_128x128_dinosmall_fp16_lr5e-5/best.pth``): a dict whose ``model``
  is the ProtoNet state dict (``backbone.*`` keys of a DINO ViT, plus the
  cosine classifier's ``scale_cls`` and ``bias``), an ``args``
  ``argparse.Namespace`` and possibly optimizer / lr_scheduler / epoch entries.
  Tensors may be fp16. Its checkpoints were trained at 128x128, the default
  input size here.
- ``dino``: DINO's released backbones (``dino_deitsmall16_pretrain.pth`` ...),
  a plain state dict without prefix, or DINO's full training checkpoints (a
  dict with ``teacher`` / ``student`` whose keys carry ``module.backbone.`` or
  ``backbone.``; the teacher is used, its projection ``head.`` dropped).
  Default input size 224.

DINO's ViT key names are timm's (cls_token, pos_embed, patch_embed.proj,
blocks.N.{norm1,attn.qkv,attn.proj,norm2,mlp.fc1,mlp.fc2}, norm), so a
checkpoint loads with ``strict=True`` once prefixes are stripped and the
position embeddings are resampled to the input size's patch grid.

Checkpoints are read with ``torch.load(weights_only=True)``: no code in a
file is ever executed.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sgcli.device import resolve_device
from sgcli.errors import ConfigError, SgcliError
from sgcli.fewshot.base import Embedder, l2_normalise
from sgcli.store.digest import checkpoint_digest, state_sha256

#: arch -> (embed dim, patch size, heads); all are 12 blocks deep with MLP ratio 4
ARCHS: dict[str, tuple[int, int, int]] = {
    "vit_small_patch16": (384, 16, 6),
    "vit_small_patch8": (384, 8, 6),
    "vit_base_patch16": (768, 16, 12),
    "vit_base_patch8": (768, 8, 12),
}
DEPTH = 12
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
#: ProtoNet's initial cosine-classifier parameters (PMF), used when a file lacks them
PMF_SCALE_CLS, PMF_BIAS = 10.0, 0.0
DEFAULT_INPUT = {"pmf": 128, "dino": 224}

#: hex digits of the checkpoint SHA-256 kept in ``config()``
_SHA_DIGITS = 16

_PMF_HINT = "pass --checkpoint PATH (PMF's best.pth or DINO's dino_deitsmall16_pretrain.pth)"


@dataclass(frozen=True)
class VitConfig:
    """Which ViT checkpoint to load and how to run it."""

    checkpoint: Path  # PMF best.pth or a DINO backbone / training checkpoint
    arch: str | None = None  # one of ARCHS; None = detect from the checkpoint's tensor shapes
    input_size: int | None = None  # crop side in pixels; None = 128 for pmf, 224 for dino
    device: str = "cpu"  # torch device the forward passes run on
    batch_size: int = 64  # crops per forward pass


# ---- checkpoint files ---------------------------------------------------------------------------


def _safe_globals():
    """Context allowing ``argparse.Namespace`` in a weights-only load (PMF/DINO pickle their args)."""
    ctx = getattr(torch.serialization, "safe_globals", None)
    if ctx is not None:
        return ctx([argparse.Namespace])
    add = getattr(torch.serialization, "add_safe_globals", None)  # torch 2.4
    if add is not None:
        add([argparse.Namespace])
    return contextlib.nullcontext()


def _first_line(exc: BaseException, limit: int = 160) -> str:
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).strip().splitlines()
    line = text[0].strip() if text else type(exc).__name__
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _load_file(path: Path) -> object:
    path = Path(path)
    if not path.is_file():
        raise SgcliError(f"{path}: checkpoint not found; {_PMF_HINT}")
    try:
        with _safe_globals():
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch.load raises many types for a bad file
        message = str(exc)
        refused = re.search(r"Unsupported global: GLOBAL ([\w.]+)", message)
        if refused:
            raise SgcliError(
                f"{path}: not a loadable PyTorch checkpoint: it pickles {refused.group(1)}, which "
                "a safe weights-only load refuses; re-save its tensors, e.g. "
                "torch.save({'model': ckpt['model']}, 'clean.pth')"
            ) from None
        detail = _first_line(exc)
        if detail.startswith("Weights only load failed"):
            detail = "corrupt or not pickled tensors"
        raise SgcliError(
            f"{path}: not a loadable PyTorch checkpoint ({type(exc).__name__}: {detail}); "
            "pass PMF's best.pth or a DINO .pth file"
        ) from None


def _is_state_dict(obj: object) -> bool:
    return (
        isinstance(obj, dict)
        and len(obj) > 0
        and all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in obj.items())
    )


def _strip(state: dict, prefix: str) -> dict:
    return {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}


def _float32(state: dict) -> dict[str, torch.Tensor]:
    """Floating tensors as float32 (PMF saves fp16), detached, on the CPU."""
    out = {}
    for k, v in state.items():
        v = v.detach().cpu()
        if v.dtype == torch.float16:
            # numpy's single-threaded cast: torch's is ~10x slower on many small tensors
            # when its thread pool competes for busy cores.
            v = torch.from_numpy(v.numpy().astype(np.float32))
        elif v.is_floating_point():
            v = v.float()
        out[k] = v
    return out


def _scalar(value: object, default: float) -> float:
    if value is None:
        return default
    if isinstance(value, torch.Tensor):
        return float(value.detach().float().reshape(-1)[0]) if value.numel() else default
    return float(value)


def _sample_keys(keys, n: int = 3) -> str:
    keys = list(keys)
    shown = ", ".join(keys[:n])
    return shown + (", ..." if len(keys) > n else "")


def _has_backbone(model: object) -> bool:
    """Whether ``model`` is a ProtoNet state dict: tensors under backbone.* (or module.backbone.*)."""
    return isinstance(model, dict) and any(
        isinstance(k, str) and k.startswith(("backbone.", "module.backbone.")) for k in model
    )


def load_pmf_checkpoint(path: Path) -> tuple[dict[str, torch.Tensor], dict]:
    """The ViT backbone state (no prefix, float32) and the extras of a PMF checkpoint.

    Returns:
        ``(backbone_state, extras)``; extras holds ``scale_cls`` and ``bias``
        (floats, ProtoNet's cosine classifier: logits = scale_cls * (cos + bias))
        and ``args`` (the training arguments as a dict, empty if absent).
    """
    path = Path(path)
    raw = _load_file(path)
    model = raw.get("model") if isinstance(raw, dict) else None
    if not _has_backbone(model):
        raise SgcliError(
            f"{path}: not a PMF checkpoint (no 'model' with backbone.* keys); "
            "for a DINO backbone use --embedder dino"
        )
    state = {k: v for k, v in model.items() if isinstance(v, torch.Tensor)}
    # A DistributedDataParallel-wrapped ProtoNet would carry "module." first.
    if not any(k.startswith("backbone.") for k in state):
        state = _strip(state, "module.")
    backbone = _strip(state, "backbone.")
    args = raw.get("args")
    if isinstance(args, argparse.Namespace):
        args = vars(args)
    extras = {
        "scale_cls": _scalar(state.get("scale_cls", raw.get("scale_cls")), PMF_SCALE_CLS),
        "bias": _scalar(state.get("bias", raw.get("bias")), PMF_BIAS),
        "args": dict(args) if isinstance(args, dict) else {},
    }
    return _float32(backbone), extras


def load_dino_checkpoint(path: Path) -> dict[str, torch.Tensor]:
    """The ViT backbone state (no prefix, float32) of a DINO backbone or training checkpoint."""
    path = Path(path)
    raw = _load_file(path)
    if not isinstance(raw, dict):
        raise SgcliError(
            f"{path}: not a ViT-S/B checkpoint (a {type(raw).__name__}, not a state dict); "
            "pass DINO's dino_deitsmall16_pretrain.pth or a DINO training checkpoint"
        )
    if _has_backbone(raw.get("model")):
        raise SgcliError(
            f"{path}: a PMF checkpoint (a 'model' with backbone.* keys), not a DINO backbone; "
            "use --embedder pmf"
        )
    if isinstance(raw.get("teacher"), dict) or isinstance(raw.get("student"), dict):
        state = raw.get("teacher") if isinstance(raw.get("teacher"), dict) else raw["student"]
        state = {k: v for k, v in state.items() if isinstance(v, torch.Tensor)}
        for prefix in ("module.", "backbone."):
            if any(k.startswith(prefix) for k in state):
                state = _strip(state, prefix)
    elif _is_state_dict(raw):
        state = raw
        if all(k.startswith("module.") for k in state):
            state = _strip(state, "module.")
        if all(k.startswith("backbone.") or k.startswith("head.") for k in state):
            state = _strip(state, "backbone.")
    else:
        raise SgcliError(
            f"{path}: not a ViT-S/B checkpoint (a dict of {_sample_keys(raw)}, not a state dict); "
            "pass DINO's dino_deitsmall16_pretrain.pth or a DINO training checkpoint"
        )
    state = {k: v for k, v in state.items() if not k.startswith("head.")}
    return _float32(state)


# ---- model --------------------------------------------------------------------------------------


def detect_arch(state: dict[str, torch.Tensor], path: Path | str = "checkpoint") -> str:
    """The ARCHS name fitting a backbone state's shapes (embed dim, patch size, depth)."""
    weight = state.get("patch_embed.proj.weight")
    if weight is None or "pos_embed" not in state or "cls_token" not in state:
        missing = [
            k for k in ("cls_token", "pos_embed", "patch_embed.proj.weight") if k not in state
        ]
        raise SgcliError(
            f"{path}: not a ViT-S/B checkpoint (no {', '.join(missing)}; it holds "
            f"{_sample_keys(state) or 'no tensors'}); pass a PMF or DINO ViT checkpoint"
        )
    dim, patch = int(weight.shape[0]), int(weight.shape[-1])
    depth = len({k.split(".")[1] for k in state if k.startswith("blocks.")})
    size = {384: "small", 768: "base"}.get(dim)
    if size is None or patch not in (8, 16) or weight.ndim != 4 or depth != DEPTH:
        raise SgcliError(
            f"{path}: not a ViT-S/B checkpoint (embed dim {dim}, patch {patch}, {depth} blocks; "
            f"supported: embed dim 384 or 768, patch 8 or 16, {DEPTH} blocks)"
        )
    return f"vit_{size}_patch{patch}"


def build_vit(arch: str, input_size: int) -> torch.nn.Module:
    """A randomly initialised timm ViT (no head, CLS-token pooling after the final norm).

    timm's own (slow) weight initialisation is skipped, as the weights are
    loaded right after: the layers keep PyTorch's default initialisation.
    """
    from timm.models.vision_transformer import VisionTransformer

    if arch not in ARCHS:
        raise ConfigError(f"--arch {arch!r} is not one of {', '.join(ARCHS)}")
    dim, patch, heads = ARCHS[arch]
    if input_size <= 0 or input_size % patch:
        raise ConfigError(
            f"--input-size {input_size} must be a positive multiple of {arch}'s patch size {patch}"
        )
    model = VisionTransformer(
        img_size=input_size,
        patch_size=patch,
        embed_dim=dim,
        depth=DEPTH,
        num_heads=heads,
        mlp_ratio=4.0,
        qkv_bias=True,
        num_classes=0,
        global_pool="token",
        class_token=True,
        weight_init="skip",
    )
    # "skip" leaves these two as torch.empty: give them timm's initial distributions.
    with torch.no_grad():
        torch.nn.init.trunc_normal_(model.pos_embed, std=0.02)
        torch.nn.init.normal_(model.cls_token, std=1e-6)
    return model


def resample_pos_embed(pos_embed: torch.Tensor, grid: int) -> torch.Tensor:
    """(1, 1 + G*G, D) position embeddings resampled to a grid x grid patch grid, CLS kept.

    PMF and DINO store the 224-px embeddings (14x14 for patch 16) and
    interpolate them on the fly in every forward pass: bicubic, no
    antialiasing, with a scale factor of (grid + 0.1) / G (DINO's 0.1 offset
    against rounding). Here they are resampled once with timm's
    ``resample_abs_pos_embed`` (bicubic, no antialiasing, exact size), so the
    features at input sizes other than 224 can differ slightly from PMF's own
    code; at 224 they are identical.
    """
    from timm.layers import resample_abs_pos_embed

    if pos_embed.shape[1] == 1 + grid * grid:
        return pos_embed
    return resample_abs_pos_embed(
        pos_embed,
        new_size=[grid, grid],
        num_prefix_tokens=1,
        interpolation="bicubic",
        antialias=False,
    )


def vit_from_state(
    state: dict[str, torch.Tensor],
    input_size: int,
    arch: str | None = None,
    path: Path | str = "checkpoint",
) -> tuple[torch.nn.Module, str]:
    """A timm ViT at ``input_size`` loaded strictly from a backbone state; returns (model, arch)."""
    detected = detect_arch(state, path)
    if arch is None:
        arch = detected
    elif arch not in ARCHS:
        raise ConfigError(f"--arch {arch!r} is not one of {', '.join(ARCHS)}")
    elif arch != detected:
        raise SgcliError(
            f"{path}: holds a {detected} but --arch {arch} was given; drop --arch to detect it"
        )
    patch = ARCHS[arch][1]
    model = build_vit(arch, input_size)
    pos = state["pos_embed"]
    tokens = pos.shape[1] - 1 if pos.ndim == 3 else -1
    side = math.isqrt(tokens) if tokens > 0 else 0
    if side * side != tokens or pos.shape[-1] != ARCHS[arch][0]:
        raise SgcliError(
            f"{path}: not a ViT-S/B checkpoint (pos_embed of shape {tuple(pos.shape)}, "
            "expected (1, 1 + G*G, dim))"
        )
    state = dict(state)
    state["pos_embed"] = resample_pos_embed(pos, input_size // patch)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        expected = set(model.state_dict())
        missing = sorted(expected - set(state))
        unexpected = sorted(set(state) - expected)
        detail = (
            f"missing {_sample_keys(missing)}; unexpected {_sample_keys(unexpected)}"
            if missing or unexpected
            else _first_line(exc)
        )
        raise SgcliError(
            f"{path}: not a ViT-S/B checkpoint (keys do not fit {arch}: {detail})"
        ) from None
    return model.eval(), arch




# ---- embedders ----------------------------------------------------------------------------------


class _VitEmbedder(Embedder):
    """CLS features of a ViT on ImageNet-normalised masked crops."""

    finetunable = True

    def __init__(self, config: VitConfig, model: torch.nn.Module | None = None) -> None:
        if config.batch_size < 1:
            raise ConfigError(f"--batch-size must be >= 1, got {config.batch_size}")
        self.settings = config
        self.device = resolve_device(config.device)
        self.input_size = int(config.input_size or DEFAULT_INPUT[self.name])
        if model is None:
            path = Path(config.checkpoint)
            state = self._load_state(path)
            model, self.arch = vit_from_state(state, self.input_size, config.arch, path)
            self._digest = checkpoint_digest(path, _SHA_DIGITS)
        else:
            state = model.state_dict()
            self.arch = config.arch or _arch_of(state)
            self._digest = {
                "checkpoint": None,
                "weights_sha256": state_sha256(state, typed=False)[:_SHA_DIGITS],
            }
        self.model = model.to(self.device).eval()
        self.dim = int(getattr(model, "num_features", 0) or self._probe_dim())
        self._mean = torch.tensor(IMAGENET_MEAN, device=self.device).view(1, 3, 1, 1)
        self._std = torch.tensor(IMAGENET_STD, device=self.device).view(1, 3, 1, 1)

    def _load_state(self, path: Path) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def _probe_dim(self) -> int:
        with torch.inference_mode():
            x = torch.zeros(1, 3, self.input_size, self.input_size, device=self.device)
            return int(self.model(x).shape[-1])

    def config(self) -> dict:
        return {"name": self.name, "arch": self.arch, "input_size": self.input_size, **self._digest}

    def embed(self, crops: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return l2_normalise(self.embed_raw(crops, masks))

    def embed_raw(self, crops: np.ndarray, masks: np.ndarray) -> np.ndarray:
        # The crops are already masked (background black); the masks are not needed.
        crops = np.asarray(crops)
        s = self.input_size
        if crops.ndim != 4 or crops.shape[1:] != (s, s, 3):
            raise ValueError(
                f"{self.name}: crops of shape {crops.shape}, expected (N, {s}, {s}, 3)"
            )
        if crops.dtype != np.uint8:
            raise ValueError(f"{self.name}: crops of dtype {crops.dtype}, expected uint8")
        out = np.zeros((len(crops), self.dim), np.float32)
        bs = self.settings.batch_size
        with torch.inference_mode():
            for start in range(0, len(crops), bs):
                batch = torch.from_numpy(np.ascontiguousarray(crops[start : start + bs]))
                x = batch.to(self.device).permute(0, 3, 1, 2).float().div_(255.0)
                x = (x - self._mean) / self._std
                feats = self.model(x)
                out[start : start + len(batch)] = feats.float().cpu().numpy()
        return out


def _arch_of(state: dict[str, torch.Tensor]) -> str | None:
    try:
        return detect_arch(state)
    except SgcliError:
        return None


class PmfEmbedder(_VitEmbedder):
    """PMF's meta-trained DINO ViT-S/16 (default input 128 px, its released checkpoints).

    ``scale_cls`` and ``bias`` are ProtoNet's cosine-classifier parameters
    (logits = scale_cls * (cos + bias)); ProtoNet's initial 10 and 0 for an
    in-memory model.
    """

    name = "pmf"

    def __init__(self, config: VitConfig, model: torch.nn.Module | None = None) -> None:
        self.scale_cls, self.bias, self.train_args = PMF_SCALE_CLS, PMF_BIAS, {}
        super().__init__(config, model)

    def _load_state(self, path: Path) -> dict[str, torch.Tensor]:
        state, extras = load_pmf_checkpoint(path)
        self.scale_cls, self.bias = extras["scale_cls"], extras["bias"]
        self.train_args = extras["args"]
        return state


class DinoEmbedder(_VitEmbedder):
    """A self-supervised DINO ViT-S/B (default input 224 px)."""

    name = "dino"

    def _load_state(self, path: Path) -> dict[str, torch.Tensor]:
        return load_dino_checkpoint(path)
