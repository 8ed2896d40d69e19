"""Names the command line needs before anything is imported (no torch here, so ``reidmot --help`` stays fast).

``tests/test_lazy_cli.py`` checks that they equal :data:`reidmot.reid.models.MODEL_NAMES`,
:data:`~reidmot.reid.models.EMBEDDING_DIMS` and the keys of :data:`reidmot.reid.training.PRESETS`.
"""

MODEL_NAMES = ("resnet18", "resnet50", "mobilenet_v2", "mobilenet_v3_small", "vit_b_16", "vit_b_32", "swin_t", "mgn",
               "osnet_x1_0", "osnet_x0_75", "osnet_x0_5", "osnet_x0_25")
#: the descriptor without a network (needs no torch)
HANDCRAFTED_MODELS = ("color_histogram",)
EMBEDDING_DIMS = (128, 256, 512, 1024, 2048)
TRAIN_PRESETS = ("paper", "strong_baseline")
