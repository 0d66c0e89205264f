"""Inference paths of the world model: the exact float32 default and opt-in approximate or compiled ones.

Encode paths (``make_encoder``) map images ``(B, T, V, 3, H, W)`` to latents ``(B, T, D)``:

- ``fp32`` (default, exact): ``ContactGuardWMPolicy.encode``.
- ``bf16``: the same under ``torch.autocast("cpu" | "cuda", torch.bfloat16)`` (approximate; fast where the
  CPU has bf16 matrix units, AMX or AVX512-BF16, or on a GPU).
- ``int8``: the backbone's Linear layers replaced by dynamically quantised int8 ones (per-channel int8
  weights, per-tensor int8 activations; torch's ``quantize_dynamic``, CPU only; approximate).

Rollout paths (``make_rollout``) map ``(context (B, C, D), actions (B, K, A), state)`` to ``(B, K, D)``:

- ``fp32`` (default, exact): ``ContactGuardWMPolicy.rollout``.
- ``bf16``: ``rollout(dtype=torch.bfloat16)`` (approximate).
- ``compiled``: one rollout step (the predictor's blocks and head at B=1, the 3-token attention written out
  as two small matrix products and a softmax) compiled ahead of time by AOTInductor with max-autotune GEMMs;
  the loop stays in Python and calls it K times. Float32, equal to ``fp32`` up to the order of float
  additions (relative error ~1e-5 at K=30). Needs a C++ compiler; compiling takes one to two minutes, and
  the package is cached on disk (``CONTACTGUARD_CACHE``, default ``~/.cache/lerobot_contactguard``) under the
  world model's fingerprint. Other batch sizes and ``use_state`` models use ``fp32``.

A path that cannot be built here (no compiler, no quantised engine) logs a warning and falls back to
``fp32``; nothing here raises at import.
"""

import copy
import logging
import os
from collections.abc import Callable
from pathlib import Path

import torch
from torch import Tensor, nn

logger = logging.getLogger(__name__)

ENCODE_PATHS = ("fp32", "bf16", "int8")
ROLLOUT_PATHS = ("fp32", "bf16", "compiled")

EncodeFn = Callable[[Tensor], Tensor]
RolloutFn = Callable[..., Tensor]


def check_path(kind: str, path: str) -> None:
    """Raises ValueError naming the choices when ``path`` is not an ``encode``/``rollout`` path."""
    choices = ENCODE_PATHS if kind == "encode" else ROLLOUT_PATHS
    if path not in choices:
        raise ValueError(f"`{kind}_path` must be one of {choices}, got {path!r}.")


# ----- encode ------------------------------------------------------------------------------------------
def make_encoder(world_model, path: str = "fp32") -> tuple[EncodeFn, str]:
    """The encode function of ``path`` and the path actually used (``fp32`` after a fallback)."""
    check_path("encode", path)
    if path == "bf16":
        device_type = next(world_model.parameters()).device.type

        def encode_bf16(images: Tensor) -> Tensor:
            with torch.autocast(device_type, dtype=torch.bfloat16):
                return world_model.encode(images).float()

        return encode_bf16, path
    if path == "int8":
        try:
            quantised = _int8_encoder(world_model)
        except Exception as err:  # no quantised engine (e.g. a GPU model, an unsupported CPU build)
            logger.warning(
                "encode_path='int8' is unavailable here (%s: %s); using fp32.", type(err).__name__, err
            )
            return world_model.encode, "fp32"
        return quantised, path
    return world_model.encode, "fp32"


def _int8_encoder(world_model) -> EncodeFn:
    """``world_model.encode`` with a copy of the encoder whose backbone Linears are dynamic int8."""
    if next(world_model.parameters()).device.type != "cpu":
        raise RuntimeError("dynamic int8 quantisation runs on the CPU only")
    import warnings

    encoder = copy.deepcopy(world_model.encoder).eval()
    with warnings.catch_warnings():  # torch.ao.quantization is deprecated in favour of torchao
        warnings.simplefilter("ignore")
        encoder.backbone = torch.ao.quantization.quantize_dynamic(
            encoder.backbone, {nn.Linear}, dtype=torch.qint8
        )
    with torch.inference_mode():  # fails here, not at the first observation, if the engine is missing
        encoder(torch.zeros(1, len(world_model.camera_keys), 3, encoder.image_size, encoder.image_size))

    def encode_int8(images: Tensor) -> Tensor:
        if images.ndim != 6:
            raise ValueError(f"encode expects images (B, T, V, 3, H, W), got {tuple(images.shape)}.")
        batch, time = images.shape[:2]
        z = encoder(images.flatten(0, 1))  # (B*T, D)
        return z.view(batch, time, -1)

    return encode_int8


# ----- rollout -----------------------------------------------------------------------------------------
def make_rollout(
    world_model, path: str = "fp32", cache_dir: str | Path | None = None
) -> tuple[RolloutFn, str]:
    """The rollout function of ``path`` and the path actually used (``fp32`` after a fallback)."""
    check_path("rollout", path)
    if path == "bf16":

        def rollout_bf16(context: Tensor, actions: Tensor, state: Tensor | None = None) -> Tensor:
            return world_model.rollout(context, actions, state, dtype=torch.bfloat16)

        return rollout_bf16, path
    if path == "compiled":
        try:
            return CompiledRollout(world_model, cache_dir=cache_dir), path
        except Exception as err:  # no C++ compiler, an export or inductor failure
            logger.warning(
                "rollout_path='compiled' is unavailable here (%s: %s); using fp32.", type(err).__name__, err
            )
    return world_model.rollout, "fp32"


class RolloutStep(nn.Module):
    """One rollout step at a fixed batch size: window (B, C, D), modulation (depth, 6, B, 1, D) -> next
    latent (B, D) and the slid window (B, C, D); the math of ``Predictor.rollout_hidden/rollout_head``."""

    def __init__(self, world_model):
        super().__init__()
        self.predictor = world_model.predictor
        self.residual = bool(world_model.config.residual)

    def forward(self, window: Tensor, mod: Tensor) -> tuple[Tensor, Tensor]:
        pred = self.predictor
        weights = pred.rollout_weights()
        h = pred.rollout_hidden(window, mod, weights, explicit_attention=True)  # (B, D)
        z_next = pred.rollout_head(h, weights)  # (B, D)
        if self.residual:
            z_next = window[:, -1] + z_next
        return z_next, torch.cat([window[:, 1:], z_next.unsqueeze(1)], dim=1)


class CompiledRollout:
    """``rollout`` whose step is an AOTInductor package (see the module docstring); B=1, no state."""

    batch_size = 1

    def __init__(self, world_model, cache_dir: str | Path | None = None, max_autotune: bool = True):
        if world_model.config.use_state:
            raise ValueError("the compiled rollout does not support use_state world models")
        self.world_model = world_model
        self.step = _load_or_compile_step(world_model, self.batch_size, cache_dir, max_autotune)

    def __call__(self, context: Tensor, actions: Tensor, state: Tensor | None = None) -> Tensor:
        wm = self.world_model
        if context.shape[0] != self.batch_size or state is not None or context.device.type != "cpu":
            return wm.rollout(context, actions, state)
        wm._check_context(context, actions, action_axes=3)
        pred = wm.predictor
        batch, horizon = actions.shape[:2]
        cond = wm.action_embedder(actions).reshape(batch * horizon, -1)  # (K, D)
        mods = pred.rollout_modulation(pred.modulation(cond))  # (depth, 6, K, 1, D)
        mods = mods.permute(2, 0, 1, 3, 4).unsqueeze(3).contiguous()  # (K, depth, 6, 1, 1, D)
        window, latents = context.contiguous(), []
        for k in range(horizon):
            z_next, window = self.step(window, mods[k])
            latents.append(z_next)
        return torch.stack(latents, dim=1)  # (1, K, D)


def cache_root(cache_dir: str | Path | None = None) -> Path:
    """Where compiled packages are kept: ``cache_dir``, else $CONTACTGUARD_CACHE, else ~/.cache/..."""
    if cache_dir is not None:
        return Path(cache_dir)
    default = Path.home() / ".cache" / "lerobot_contactguard"
    return Path(os.environ.get("CONTACTGUARD_CACHE", default)) / "compiled"


def _load_or_compile_step(world_model, batch: int, cache_dir, max_autotune: bool):
    """The AOTInductor runner of :class:`RolloutStep`, from the cache or compiled (and cached) now."""
    import torch._inductor

    tag = f"{world_model.fingerprint()[:24]}-b{batch}-t{torch.__version__}-{int(max_autotune)}"
    path = cache_root(cache_dir) / f"rollout_step-{tag}.pt2"
    if path.is_file():
        try:
            return torch._inductor.aoti_load_package(str(path))
        except Exception as err:
            logger.warning("compiled rollout %s could not be loaded (%s); compiling again.", path, err)
    cfg = world_model.config
    window = torch.zeros(batch, cfg.n_context, cfg.latent_dim)
    mod = torch.zeros(cfg.depth, 6, batch, 1, cfg.latent_dim)
    step = RolloutStep(world_model).eval()
    logger.info("compiling the rollout step (AOTInductor, max_autotune=%s): one to two minutes", max_autotune)
    path.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        exported = torch.export.export(step, (window, mod))
        tmp = path.with_suffix(f".{os.getpid()}.tmp.pt2")
        torch._inductor.aoti_compile_and_package(
            exported,
            package_path=str(tmp),
            inductor_configs={"freezing": True, "max_autotune": max_autotune},
        )
    os.replace(tmp, path)
    return torch._inductor.aoti_load_package(str(path))
