"""Reading weight files safely, and telling trained from untrained appearance models.

:func:`load_weights` is the only ``torch.load`` of the ReID code: always ``weights_only=True`` (tensors and
plain containers; a file that needs arbitrary unpickling is refused, never executed), and every failure — a
missing, truncated or corrupt file, or a pickle with code in it — is one ``ValueError`` line naming the file.

:func:`untrained_reason` says, before any work starts and without building a network, why an appearance model
would be randomly initialised (``None`` when it is trained). Random networks give cosine ≥ 0.9 for most crop
pairs, so the tracking and study commands refuse them unless ``allow_untrained`` is set (for timing runs).

* ``color_histogram``: needs no weights (trained = not applicable);
* a reidmot training checkpoint (as the model or as ``weights``): trained;
* a Torchreid OSNet checkpoint: trained (the network's own 512-d feature);
* a torchvision backbone state dict for a zoo name: the BNNeck projection to ``d`` is random → untrained;
* a zoo name without weights: untrained;
* an ONNX file: trained unless its metadata says ``reidmot.trained = false`` (what
  :func:`reidmot.reid.export.export_onnx` writes for an untrained model); foreign ONNX files are trusted.
"""

from __future__ import annotations

from pathlib import Path

COLOR_HISTOGRAM_NAMES = ("color_histogram", "colorhist", "histogram")


def load_weights(path, map_location="cpu"):
    """``torch.load(path, weights_only=True)`` with one-line errors naming ``path``."""
    import pickle
    import zipfile

    import torch

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: weights file not found")
    try:
        return torch.load(p, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        if "Unsupported global" in str(err):
            raise ValueError(
                f"{p}: refused: the file holds pickled Python objects besides tensors, and unpickling them can "
                f"execute code (weights are read with torch.load(weights_only=True) only)"
            ) from None
        raise ValueError(f"{p}: corrupt or truncated weights file (UnpicklingError)") from None
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError, KeyError, AttributeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"{p}: corrupt or truncated weights file ({type(err).__name__}: {first[:160]})") from None


def _onnx_metadata(path) -> dict:
    try:
        import onnx

        proto = onnx.load(str(path), load_external_data=False)
        return {p.key: p.value for p in proto.metadata_props}
    except ImportError:  # pragma: no cover - onnx comes with onnxruntime in the reid extra
        import onnxruntime as ort

        return dict(ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).get_modelmeta()
                    .custom_metadata_map)
    except Exception as err:  # noqa: BLE001 - any parse failure of a user file
        raise ValueError(f"{path}: not a readable ONNX file ({type(err).__name__})") from None


def _onnx_reason(path) -> str | None:
    meta = _onnx_metadata(path)
    if meta.get("reidmot.trained", "true").lower() == "false":
        why = meta.get("reidmot.untrained_reason", "exported from an untrained model")
        return f"{path}: {why}"
    return None


def is_reidmot_checkpoint_obj(obj) -> bool:
    return isinstance(obj, dict) and "model_config" in obj and "model" in obj


def _looks_like_torchreid_osnet(sd) -> bool:
    if isinstance(sd, dict) and "state_dict" in sd and isinstance(sd["state_dict"], dict):
        sd = sd["state_dict"]
    if not isinstance(sd, dict):
        return False
    keys = {(k[7:] if k.startswith("module.") else k) for k in sd}
    return "conv1.conv.weight" in keys and "fc.0.weight" in keys


def untrained_reason(model: str, weights=None) -> str | None:
    """Why ``model`` (+ ``weights``) would embed with random parameters, or ``None`` if it is trained."""
    name = str(model)
    if name in COLOR_HISTOGRAM_NAMES:
        return None
    if name.endswith(".onnx"):
        return _onnx_reason(name)
    if weights is None:
        if Path(name).is_file():  # a reidmot checkpoint given as the model
            return None
        if name.endswith((".pt", ".pth", ".tar")) or "/" in name:
            raise FileNotFoundError(f"{name}: ReID model file not found")
        return (f"ReID model {name!r} has no weights: a randomly initialised network gives cosine >= 0.9 for most "
                f"crop pairs (pass trained weights, or --allow-untrained for timing only)")
    w = str(weights)
    if w.endswith(".onnx"):
        return _onnx_reason(w)
    obj = load_weights(w)
    if is_reidmot_checkpoint_obj(obj):
        return None
    if name.startswith("osnet") and _looks_like_torchreid_osnet(obj):
        return None
    return (f"{w}: backbone-only weights for {name!r}: its BNNeck projection to d is randomly initialised "
            f"(train it with 'reidmot reid train --init/--pretrained', or --allow-untrained for timing only)")


def check_trained(model: str, weights=None, allow_untrained: bool = False, warn=None) -> str | None:
    """Raise ``ValueError`` when the model is untrained, unless ``allow_untrained`` (then return the reason and
    warn once: through ``warn(line)`` when given, else through the project's logger)."""
    reason = untrained_reason(model, weights)
    if reason is None:
        return None
    if not allow_untrained:
        raise ValueError(f"untrained appearance model: {reason}")
    text = f"untrained appearance model allowed (--allow-untrained): {reason}"
    if warn is not None:
        warn(f"warning: {text}")
    else:
        from reidmot.log import get_logger

        get_logger(__name__).warning(text)
    return reason


def model_trained_metadata(model) -> dict:
    """ONNX metadata recording whether ``model`` (a ReIDModel) was loaded with trained weights."""
    trained = getattr(model, "trained", None)
    if trained is None:
        return {}
    meta = {"reidmot.trained": "true" if trained else "false"}
    if not trained:
        meta["reidmot.untrained_reason"] = getattr(model, "untrained_reason", "") or "exported from an untrained model"
    return meta


__all__ = ["check_trained", "load_weights", "model_trained_metadata", "untrained_reason"]
