"""The ReID model zoo: torchvision backbones, OSNet, MGN, all ending in the paper's BNNeck head.

``build_model(name, embedding_dim=d, num_classes=C, pretrained=False)`` returns a :class:`ReIDModel`:

* ``model(x)`` → ``(B, d)`` float32 L2-normalised embeddings (``f_norm`` of the paper, used for inference and
  for the triplet loss); ``model(x, return_logits=True)`` → ``(f_norm, logits)`` for cross-entropy.
* ``x`` is an ImageNet-normalised RGB batch ``(B, 3, H, W)`` of size ``model.input_size`` = ``(H, W)``
  (:mod:`reidmot.reid.transforms` does the preprocessing, in one place).

BNNeck head (Luo et al. 2019, paper Eq. 1): ``f = BN(W_proj f_backbone)`` with a bias-free ``Linear``
projection to
``d`` and a ``BatchNorm1d`` (its shift frozen at 0, as in BNNeck); ``f_norm = f / ||f||``; the classifier is a
bias-free *cosine* classifier ``logits = s · f_norm · (W / ||W||)ᵀ`` (scale ``s = classifier_scale``, default
16),
which keeps cross-entropy well conditioned on unit-norm features.

Input sizes: every CNN (ResNet, MobileNet, OSNet, MGN) and Swin-T take 256×128 (H×W). torchvision's Swin-T
handles any size (windows are padded); its relative position bias is per-window, so nothing is resized.
ViT-B/16 and ViT-B/32 are built for 224×224 and then adapted to 256×128: their learned position embeddings
(14×14 / 7×7 grid + class token) are bicubically interpolated to the 16×8 / 8×4 patch grid (as in TransReID),
both for random initialisation and when ImageNet weights are loaded. ``input_size=`` overrides the size
(e.g. 64×32 for quick CPU experiments; must be a multiple of the patch size for ViTs).

Weights: ``pretrained=True`` loads torchvision's ImageNet weights **only from the local torch hub cache**
(``~/.cache/torch/hub/checkpoints``; nothing is ever downloaded); ``pretrained="file.pth"`` loads a local
torchvision (or, for OSNet, Torchreid) state dict into the backbone. Full ReID checkpoints written by training
are loaded with :func:`load_checkpoint_weights`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from reidmot.reid.mgn import MGNBackbone
from reidmot.reid.osnet import OSNET_CHANNELS, build_osnet, load_torchreid_osnet
from reidmot.reid.weights import load_weights

TORCHVISION_MODELS = (
    "resnet18",
    "resnet50",
    "mobilenet_v2",
    "mobilenet_v3_small",
    "vit_b_16",
    "vit_b_32",
    "swin_t",
)
OSNET_MODELS = tuple(OSNET_CHANNELS)
MODEL_NAMES = TORCHVISION_MODELS + ("mgn",) + OSNET_MODELS
EMBEDDING_DIMS = (128, 256, 512, 1024, 2048)
DEFAULT_INPUT_SIZE = (256, 128)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a model (stored in checkpoints and ONNX metadata)."""

    name: str
    embedding_dim: int = 512
    num_classes: int = 0
    head: str = "bnneck"  # or "native" (OSNet only: the checkpoint's own 512-d fc feature)
    input_size: tuple[int, int] = DEFAULT_INPUT_SIZE
    classifier_scale: float = 16.0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["input_size"] = list(self.input_size)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        d = dict(d)
        d["input_size"] = tuple(d.get("input_size", DEFAULT_INPUT_SIZE))
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


# ----------------------------------------------------------------------------------------------- heads
class CosineClassifier(nn.Module):
    """Bias-free cosine classifier: ``s · x · normalize(W)ᵀ`` (x assumed L2-normalised)."""

    def __init__(self, in_features: int, num_classes: int, scale: float = 16.0):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(num_classes, in_features))
        nn.init.normal_(self.weight, std=0.01)
        self.scale = float(scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.scale * F.linear(x, F.normalize(self.weight, dim=1))


class BNNeckHead(nn.Module):
    """Linear projection → BatchNorm1d → L2 normalisation, plus a cosine classifier for CE (paper Eq. 1)."""

    def __init__(self, in_features: int, embedding_dim: int, num_classes: int = 0, scale: float = 16.0):
        super().__init__()
        self.proj = nn.Linear(in_features, embedding_dim, bias=False)
        self.bn = nn.BatchNorm1d(embedding_dim)
        self.bn.bias.requires_grad_(False)  # BNNeck: no shift
        nn.init.kaiming_normal_(self.proj.weight, mode="fan_out")
        self.classifier = CosineClassifier(embedding_dim, num_classes, scale) if num_classes else None

    def forward(self, feat: torch.Tensor, return_logits: bool = False):
        f_norm = F.normalize(self.bn(self.proj(feat)), dim=1)
        if not return_logits:
            return f_norm
        if self.classifier is None:
            raise RuntimeError("this model was built with num_classes=0: no classifier for cross-entropy")
        return f_norm, self.classifier(f_norm)


class NativeOSNetHead(nn.Module):
    """OSNet's own head: L2 normalisation of the 512-d ``fc`` feature; Torchreid's linear classifier for
    CE."""

    def __init__(self, osnet: nn.Module):
        super().__init__()
        self._osnet = [osnet]  # not a submodule (avoids duplicate parameters); the backbone owns it

    def forward(self, feat: torch.Tensor, return_logits: bool = False):
        f_norm = F.normalize(feat, dim=1)
        if not return_logits:
            return f_norm
        cls = self._osnet[0].classifier
        if cls is None:
            raise RuntimeError("this OSNet was built with num_classes=0: no classifier for cross-entropy")
        return f_norm, cls(feat)


# ------------------------------------------------------------------------------------------- backbones
class _Pooled(nn.Module):
    """A convolutional feature extractor followed by global average pooling → ``(B, C)``."""

    def __init__(self, features: nn.Module, out_features: int):
        super().__init__()
        self.features = features
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.out_features = out_features

    def forward(self, x):
        return self.pool(self.features(x)).flatten(1)


class ResNetBackbone(nn.Module):
    def __init__(self, resnet: nn.Module):
        super().__init__()
        r = resnet
        self.stem = nn.Sequential(r.conv1, r.bn1, r.relu, r.maxpool)
        self.layer1, self.layer2, self.layer3, self.layer4 = r.layer1, r.layer2, r.layer3, r.layer4
        self.out_features = r.fc.in_features

    def forward(self, x):
        x = self.layer4(self.layer3(self.layer2(self.layer1(self.stem(x)))))
        return x.mean(dim=(2, 3))


class SwinBackbone(nn.Module):
    def __init__(self, swin: nn.Module):
        super().__init__()
        self.features, self.norm, self.permute = swin.features, swin.norm, swin.permute
        self.out_features = swin.head.in_features

    def forward(self, x):
        x = self.permute(self.norm(self.features(x)))  # (B, C, h, w)
        return x.mean(dim=(2, 3))


def interpolate_pos_embedding(pos: torch.Tensor, old_grid: tuple[int, int], new_grid: tuple[int, int]) -> torch.Tensor:
    """Resize ViT position embeddings ``(1, 1 + gh*gw, C)`` (class token first) to a new patch grid
    (bicubic)."""
    cls_tok, grid = pos[:, :1], pos[:, 1:]
    if tuple(old_grid) == tuple(new_grid):
        return pos
    c = grid.shape[-1]
    grid = grid.reshape(1, old_grid[0], old_grid[1], c).permute(0, 3, 1, 2)
    grid = F.interpolate(grid, size=new_grid, mode="bicubic", align_corners=False)
    grid = grid.permute(0, 2, 3, 1).reshape(1, new_grid[0] * new_grid[1], c)
    return torch.cat([cls_tok, grid], dim=1)


class ViTBackbone(nn.Module):
    """torchvision ViT for a non-square input: class-token feature ``(B, 768)``."""

    def __init__(self, vit: nn.Module, input_size: tuple[int, int]):
        super().__init__()
        p = vit.patch_size
        h, w = input_size
        if h % p or w % p:
            raise ValueError(f"ViT input size {input_size} must be a multiple of the patch size {p}")
        self.patch_size = p
        self.conv_proj = vit.conv_proj
        self.class_token = vit.class_token
        old = vit.image_size // p
        self.grid = (h // p, w // p)
        self.pos_embedding = nn.Parameter(
            interpolate_pos_embedding(vit.encoder.pos_embedding.data, (old, old), self.grid).clone()
        )
        self.dropout, self.layers, self.ln = vit.encoder.dropout, vit.encoder.layers, vit.encoder.ln
        self.out_features = vit.hidden_dim

    def forward(self, x):
        x = self.conv_proj(x).flatten(2).transpose(1, 2)  # (B, N, C)
        tok = self.class_token.expand(x.shape[0], -1, -1)
        x = torch.cat([tok, x], dim=1) + self.pos_embedding
        x = self.ln(self.layers(self.dropout(x)))
        return x[:, 0]


class OSNetBackbone(nn.Module):
    """Torchreid-layout OSNet as a backbone; ``forward`` gives its 512-d ``fc`` feature."""

    def __init__(self, osnet: nn.Module):
        super().__init__()
        self.net = osnet
        self.out_features = osnet.feature_dim

    def forward(self, x):
        return self.net(x)


def _torchvision_weights_file(name: str) -> Path:
    import torchvision

    weights = torchvision.models.get_model_weights(name).DEFAULT
    fname = Path(weights.url).name
    path = Path(torch.hub.get_dir()) / "checkpoints" / fname
    if not path.is_file():
        raise FileNotFoundError(
            f"ImageNet weights for {name} are not in the local cache ({path}); this project never downloads. "
            f"Fetch them yourself (torchvision.models.{name}(weights='DEFAULT') once) or pass a local file."
        )
    return path


def _load_state_dict_file(path) -> dict:
    obj = load_weights(path)
    if isinstance(obj, dict) and "state_dict" in obj:
        obj = obj["state_dict"]
    if isinstance(obj, dict) and "model" in obj and isinstance(obj["model"], dict):
        obj = obj["model"]
    return {(k[7:] if k.startswith("module.") else k): v for k, v in obj.items()}


def build_backbone(name: str, pretrained=False, input_size=DEFAULT_INPUT_SIZE, num_classes: int = 0) -> nn.Module:
    """The feature extractor of ``name``: a module with ``out_features`` mapping images to ``(B, C)``."""
    import torchvision

    if name in OSNET_MODELS:
        net = build_osnet(name, num_classes=num_classes)
        if pretrained is True:
            raise FileNotFoundError("OSNet has no torchvision weights: pass a local Torchreid checkpoint path")
        if pretrained:
            load_torchreid_osnet(net, pretrained)
        return OSNetBackbone(net)
    tv_name = "mobilenet_v3_small" if name == "mgn" else name
    if tv_name not in TORCHVISION_MODELS:
        raise ValueError(f"unknown model {name!r}; choose from {', '.join(MODEL_NAMES)}")
    tv = getattr(torchvision.models, tv_name)(weights=None)
    if pretrained:
        path = _torchvision_weights_file(tv_name) if pretrained is True else Path(pretrained)
        sd = _load_state_dict_file(path)
        # ImageNet files carry the 1000-class head; a file without it (backbone-only) is fine too
        try:
            res = tv.load_state_dict(sd, strict=False)
        except RuntimeError as err:  # shape mismatches
            raise ValueError(f"{path}: not {tv_name} weights ({str(err).splitlines()[-1].strip()})") from None
        bad = [k for k in res.missing_keys if not k.startswith(("fc.", "classifier.", "head.", "heads."))]
        if bad or res.unexpected_keys:
            raise ValueError(f"{path}: not {tv_name} weights (missing {bad[:5]}, unexpected {res.unexpected_keys[:5]})")
    if name == "mgn":
        return MGNBackbone(tv)
    if tv_name.startswith("resnet"):
        return ResNetBackbone(tv)
    if tv_name == "mobilenet_v2":
        return _Pooled(tv.features, tv.last_channel)
    if tv_name == "mobilenet_v3_small":
        return _Pooled(tv.features, tv.features[-1].out_channels)
    if tv_name.startswith("vit"):
        return ViTBackbone(tv, input_size)
    return SwinBackbone(tv)


# --------------------------------------------------------------------------------------------- the model
class ReIDModel(nn.Module):
    """Backbone + head. ``forward(x)`` → L2-normalised ``(B, d)``; ``forward(x, True)`` → ``(f_norm,
    logits)``."""

    def __init__(self, backbone: nn.Module, head: nn.Module, config: ModelConfig):
        super().__init__()
        self.backbone = backbone
        self.head = head
        self.config = config

    @property
    def input_size(self) -> tuple[int, int]:
        return tuple(self.config.input_size)

    @property
    def embedding_dim(self) -> int:
        return 512 if self.config.head == "native" else self.config.embedding_dim

    def forward(self, x: torch.Tensor, return_logits: bool = False):
        return self.head(self.backbone(x), return_logits=return_logits)

    def num_parameters(self, trainable_only: bool = False) -> int:
        """Parameters used at inference (the CE classifier excluded)."""
        n = 0
        for k, p in self.named_parameters():
            if "classifier" in k or (trainable_only and not p.requires_grad):
                continue
            n += p.numel()
        return n


def build_model(
    name: str,
    embedding_dim: int = 512,
    num_classes: int = 0,
    pretrained=False,
    head: str = "bnneck",
    input_size: tuple[int, int] | None = None,
    classifier_scale: float = 16.0,
) -> ReIDModel:
    """Build a zoo model (see the module doc).

    Args:
        name: one of :data:`MODEL_NAMES`.
        embedding_dim: ``d`` of the BNNeck projection (the paper uses 128…2048; any positive int works).
        num_classes: training identities for the CE classifier (0: inference only).
        pretrained: ``False``, ``True`` (torchvision ImageNet weights from the local cache) or a local file
            (torchvision state dict; Torchreid checkpoint for OSNet).
        head: ``"bnneck"`` (default) or ``"native"`` (OSNet only: the checkpoint's own 512-d feature,
            L2-normalised; Torchreid's classifier for CE).
        input_size: ``(H, W)`` in pixels; default 256×128.
        classifier_scale: ``s`` of the cosine classifier.
    """
    if name not in MODEL_NAMES:
        raise ValueError(f"unknown model {name!r}; choose from {', '.join(MODEL_NAMES)}")
    if embedding_dim <= 0:
        raise ValueError(f"embedding_dim must be positive, got {embedding_dim}")
    if head not in ("bnneck", "native"):
        raise ValueError(f"head must be 'bnneck' or 'native', got {head!r}")
    if head == "native" and name not in OSNET_MODELS:
        raise ValueError("head='native' exists only for OSNet (its Torchreid 512-d feature)")
    size = tuple(int(v) for v in (input_size or DEFAULT_INPUT_SIZE))
    cfg = ModelConfig(name, int(embedding_dim), int(num_classes), head, size, float(classifier_scale))
    backbone = build_backbone(name, pretrained, size, num_classes=num_classes if head == "native" else 0)
    if head == "native":
        hd = NativeOSNetHead(backbone.net)
        cfg = ModelConfig(name, backbone.out_features, int(num_classes), head, size, float(classifier_scale))
    else:
        hd = BNNeckHead(backbone.out_features, embedding_dim, num_classes, classifier_scale)
    return ReIDModel(backbone, hd, cfg)


def model_from_checkpoint(path, num_classes: int | None = None, map_location="cpu") -> ReIDModel:
    """Rebuild a model from a checkpoint written by :mod:`reidmot.reid.training` (``{"config", "model", …}``).

    The classifier is dropped when ``num_classes == 0`` (inference) or kept as stored (``None``).
    """
    ck = load_weights(path, map_location=map_location)
    if not isinstance(ck, dict) or "model_config" not in ck or "model" not in ck:
        raise ValueError(f"{path}: not a reidmot ReID checkpoint (expected keys 'model_config' and 'model')")
    cfg = ModelConfig.from_dict(ck["model_config"])
    ncls = cfg.num_classes if num_classes is None else num_classes
    model = build_model(cfg.name, cfg.embedding_dim, ncls, False, cfg.head, cfg.input_size, cfg.classifier_scale)
    sd = ck["model"]
    if ncls == 0:
        sd = {k: v for k, v in sd.items() if "classifier" not in k}
    res = model.load_state_dict(sd, strict=False)
    if res.missing_keys or [k for k in res.unexpected_keys if "classifier" not in k]:
        raise ValueError(f"{path}: missing {res.missing_keys[:5]}, unexpected {res.unexpected_keys[:5]}")
    return model


def load_model(
    name_or_checkpoint: str, weights=None, embedding_dim: int | None = None, head: str | None = None, input_size=None
) -> ReIDModel:
    """Build an inference model from a zoo name plus optional weights, or from a training checkpoint.

    * ``load_model("path/to/checkpoint.pt")`` or ``load_model(name, weights="checkpoint.pt")`` with a reidmot
      checkpoint → the trained model (its ``d``; an ``embedding_dim`` that differs is refused);
    * ``load_model("osnet_x0_25", weights="osnet_x0_25_market1501.pt")`` → the Torchreid network with its own
      512-d feature (``head="native"`` unless told otherwise; an ``embedding_dim`` other than 512 is refused:
      a BNNeck head of another size would be untrained — train one with ``reid train --init``);
    * ``load_model("resnet18", weights="resnet18-f37072fd.pth")`` → ImageNet backbone + untrained BNNeck.

    The returned model has ``trained`` (bool) and ``untrained_reason`` (str or ``None``) attributes, which the
    ONNX export records (:func:`reidmot.reid.weights.untrained_reason` reads them back).
    """
    from reidmot.reid.weights import untrained_reason

    p = Path(name_or_checkpoint)
    ck_path = None
    if name_or_checkpoint not in MODEL_NAMES and p.is_file():
        ck_path = p
    elif weights is not None and _is_reidmot_checkpoint(weights):
        ck_path = Path(weights)
    if ck_path is not None:
        model = model_from_checkpoint(ck_path, num_classes=0)
        if embedding_dim is not None and int(embedding_dim) != model.embedding_dim:
            raise ValueError(f"{ck_path}: the checkpoint has d={model.embedding_dim}; --dim {embedding_dim} "
                             f"cannot change it (omit --dim, or train a model with that d)")
        model.trained, model.untrained_reason = True, None
        return model
    osnet_native = name_or_checkpoint in OSNET_MODELS and weights is not None and head in (None, "native")
    if osnet_native and embedding_dim is not None and int(embedding_dim) != 512:
        raise ValueError(f"{weights}: Torchreid OSNet weights give the network's own 512-d feature; --dim "
                         f"{embedding_dim} would need a new, untrained head (omit --dim, or fine-tune one with "
                         f"'reidmot reid train --model {name_or_checkpoint} --init {weights} --dim {embedding_dim}')")
    if head is None:
        head = "native" if osnet_native else "bnneck"
    model = build_model(name_or_checkpoint, embedding_dim or 512, 0, weights or False, head, input_size)
    if weights is None:
        reason = untrained_reason(name_or_checkpoint, None)
    elif head == "native":
        reason = None  # the Torchreid network with its own trained feature
    else:
        reason = (f"{weights}: backbone-only weights for {name_or_checkpoint!r}: its BNNeck projection to d is "
                  f"randomly initialised")
    model.trained, model.untrained_reason = reason is None, reason
    return model


def _is_reidmot_checkpoint(path) -> bool:
    if str(path).endswith(".onnx"):
        return False
    ck = load_weights(path)
    return isinstance(ck, dict) and "model_config" in ck


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
