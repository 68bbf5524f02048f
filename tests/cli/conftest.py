import pytest


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    """A real, untrained, seeded mobilenet checkpoint (torch is imported only here)."""
    torch = pytest.importorskip("torch")
    from ravencam.config import DEFAULT_CLASSES
    from ravencam.perception.checkpoint import save_checkpoint
    from ravencam.perception.models import Preprocess, build_model

    torch.manual_seed(0)
    preprocess = Preprocess(min_size=180, max_size=320)
    kwargs = {"rpn_pre_nms_top_n_test": 50, "rpn_post_nms_top_n_test": 20}
    model = build_model("mobilenet_v3_fpn", len(DEFAULT_CLASSES.ids) + 1, preprocess=preprocess, **kwargs)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pt"
    return save_checkpoint(
        path,
        model,
        arch="mobilenet_v3_fpn",
        classes=DEFAULT_CLASSES,
        preprocess=preprocess,
        model_kwargs=kwargs,
    )
