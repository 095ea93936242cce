"""Which checkpoint differences a resumed run refuses (training/resume.differences)."""

from aermani.conventions import DATA_SCHEMA
from aermani.models.base import WindowSpec, build_model
from aermani.training.resume import differences
from aermani.vehicle import arm_vehicle

ARM = arm_vehicle()


def _checkpoint_of(model) -> dict:
    return {"spec": {"history": model.spec.history, "horizon": model.spec.horizon}, "meta": {"schema": DATA_SCHEMA},
            "model_name": "regime_diffusion", "model_config": dict(model.config)}


def test_a_run_may_resume_on_another_train_path_but_not_with_another_model_setting():
    spec = WindowSpec(history=10, horizon=16, **ARM.window_dims())
    trained = build_model("regime_diffusion", spec, train_path="reference")
    ckpt = _checkpoint_of(trained)
    fused = build_model("regime_diffusion", spec, train_path="fused")
    assert fused.execution_keys == ("train_path",)
    assert differences(ckpt, 10, 16, "regime_diffusion", dict(fused.config), fused.execution_keys) == []
    # Without the model's word that train_path only chooses how it computes, the same pair is refused ...
    assert differences(ckpt, 10, 16, "regime_diffusion", dict(fused.config)) == [
        "model.config.train_path='reference' in the checkpoint, 'fused' in this run"]
    # ... and a setting that changes the function still is.
    wider = build_model("regime_diffusion", spec, train_path="fused", embed_dim=16)
    assert differences(ckpt, 10, 16, "regime_diffusion", dict(wider.config), wider.execution_keys) == [
        "model.config.embed_dim=32 in the checkpoint, 16 in this run"]


def test_a_checkpoint_from_before_a_setting_existed_resumes_at_that_settings_default():
    spec = WindowSpec(history=10, horizon=16, **ARM.window_dims())
    plain = build_model("mlp", spec)
    older = {**_checkpoint_of(plain), "model_name": "mlp"}
    older["model_config"] = {k: v for k, v in older["model_config"].items() if k != "residual"}  # written before it
    assert differences(older, 10, 16, "mlp", dict(plain.config)) == []
    affine = build_model("mlp", spec, residual="affine")
    assert differences(older, 10, 16, "mlp", dict(affine.config)) == [
        "model.config.residual='plain' in the checkpoint, 'affine' in this run"]
