"""ReID: backbones, BNNeck heads, losses, samplers, training, evaluation, embedders (torch / onnxruntime)."""
