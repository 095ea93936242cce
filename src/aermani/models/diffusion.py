"""Diffusion residual models (paper section II-E, eq. (9)-(10)).

regime_diffusion : eps_theta(H^k, k | zeta_t, tau_{t-1}, r_t) with r_t = TCN(frames); encoder and denoiser
                   trained jointly on eq. (9), no auxiliary loss (the method).
diffusion        : the same denoiser conditioned on (zeta_t, tau_{t-1}) only (DroneDiffusion baseline).

Scheduling is diffusers': DDPMScheduler for training (K = num_train_timesteps, epsilon prediction,
variance "fixed_small" = the posterior variance) and for DDPM sampling; DDIMScheduler (eta = 0) when
inference="ddim". Diffusion steps use the diffusers 0-based index: t = k - 1 for the paper's k = 1..K.

clip_sample defaults to True with clip_sample_range = 4: the predicted H^0 of every step is clamped to
[-4, 4] (standard deviations; targets are standardized). Without it the squaredcos schedule at K = 20 is
unstable: its last beta is 0.999 (alpha_bar_K ~ 6e-6), so in the first steps an eps error of 0.1 becomes
an H^0 error of ~40 that the chain does not forget. diffusers' own range 1 would cut real residuals
(standardized, not in [-1, 1]); 4 keeps all but the rarest tails. Set clip_sample=False for the plain eq. (10).

sample(frames, n, generator, final_step) is the straightforward reference loop (scheduler.step in Python);
the accelerated samplers (aermani.accel.sampler) are tested to reproduce it.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler

from aermani.accel.layers import training_layers
from aermani.models.base import ResidualModel, WindowSpec
from aermani.models.diffusion_config import DiffusionConfig, RegimeDiffusionConfig
from aermani.models.encoder import TCNEncoder
from aermani.models.layers import ReferenceLayers
from aermani.models.unet import ConditionalUNet1D


class _DiffusionResidual(ResidualModel):
    probabilistic = True
    is_diffusion = True
    use_ema = True
    execution_keys = ("train_path",)  # the reference and fused layers compute the same loss and gradients
    uses_encoder = False
    config_class = DiffusionConfig

    def __init__(self, spec: WindowSpec, config: DiffusionConfig | None = None):
        config = config or self.config_class()
        super().__init__(spec, config)
        K, beta_schedule, steps = config.num_train_timesteps, config.beta_schedule, config.inference_steps
        clip_sample, clip_sample_range, inference = config.clip_sample, config.clip_sample_range, config.inference
        config = self.config
        sched_kw = dict(
            num_train_timesteps=K, beta_schedule=beta_schedule, prediction_type="epsilon",
            clip_sample=bool(clip_sample), clip_sample_range=float(clip_sample_range),
        )
        try:
            self.train_scheduler = DDPMScheduler(variance_type="fixed_small", **sched_kw)
        except (NotImplementedError, ValueError) as e:
            raise ValueError(f"unsupported beta_schedule {beta_schedule!r}: {e}") from None
        if inference == "ddpm":
            self.scheduler = DDPMScheduler(variance_type="fixed_small", **sched_kw)
        else:
            self.scheduler = DDIMScheduler(set_alpha_to_one=True, **sched_kw)
        self.scheduler.set_timesteps(steps)
        self.encoder = self._build_encoder()
        cond_in = spec.frame_dim + (self.encoder.proj.out_features if self.encoder is not None else 0)
        self.denoiser = ConditionalUNet1D(
            spec.horizon, spec.h_dim, cond_in, down_dims=config["down_dims"], kernel_size=config["kernel_size"],
            groups=config["groups"], cond_dim=config["cond_dim"], time_dim=config["time_dim"],
            depth=config["depth"], mid_blocks=config["mid_blocks"],
        )

    def _build_encoder(self):
        return None

    # -- conditioning -----------------------------------------------------------------------
    def condition(self, frames: torch.Tensor, layers=ReferenceLayers) -> torch.Tensor:
        """(B, L+1, F) -> (B, cond_in): (zeta_t, tau_{t-1}) = the last frame, plus r_t where used."""
        self._check_frames(frames)
        now = frames[:, -1]
        if self.encoder is None:
            return now
        return torch.cat([now, self.encoder(frames, layers)], dim=-1)

    def _check_frames(self, frames):
        want = (self.spec.history + 1, self.spec.frame_dim)
        if frames.dim() != 3 or tuple(frames.shape[1:]) != want:
            raise ValueError(f"frames must have shape (B, {want[0]}, {want[1]}), got {tuple(frames.shape)}")

    # -- training ---------------------------------------------------------------------------
    def loss(self, frames: torch.Tensor, H: torch.Tensor, path: str | None = None) -> dict[str, torch.Tensor]:
        """Eq. (9): E ||eps - eps_theta(H^k, k | c)||^2, gradients through denoiser and encoder.
        path: the train_path whose layers run it (default: the config's; accel.layers.TRAIN_PATHS), all the same
        function."""
        layers = training_layers(path or self.config["train_path"], H.device)
        cond = self.condition(frames, layers)
        eps = torch.randn_like(H)
        t = torch.randint(0, self.config["num_train_timesteps"], (H.shape[0],), device=H.device)
        noisy = self.train_scheduler.add_noise(H, eps, t)
        eps_hat = self.denoiser(noisy, t, cond, layers)
        return {"loss": F.mse_loss(eps_hat, eps)}

    # -- inference --------------------------------------------------------------------------
    def sample(self, frames, n: int = 1, generator: torch.Generator | None = None, final_step: int = 0):
        """n reverse-process draws (n, B, S, h_dim). final_step=1 returns H^1, the iterate before the
        last denoising step (paper Algorithm 1); 0 returns H^0."""
        if final_step not in (0, 1):
            raise ValueError(f"final_step must be 0 (H^0) or 1 (H^1), got {final_step}")
        if final_step >= len(self.scheduler.timesteps):
            raise ValueError(f"final_step=1 needs at least 2 inference steps, have {len(self.scheduler.timesteps)}")
        B = frames.shape[0]
        cond = self.condition(frames).repeat(n, 1)
        return reference_loop(self.denoiser, self.scheduler, cond, self.spec, generator, final_step).view(
            n, B, self.spec.horizon, self.spec.h_dim
        )

    @torch.no_grad()
    def predict(self, frames, generator: torch.Generator | None = None):
        return self.sample(frames, self.config["predict_samples"], generator).mean(0)


@torch.no_grad()
def reference_loop(denoiser, scheduler, cond, spec, generator=None, final_step: int = 0):
    """The straightforward reverse process: H^K ~ N(0, I), then scheduler.step per timestep.
    Noise is drawn from `generator` in a fixed order (initial sample, then each step that adds noise),
    which the fast sampler reproduces."""
    shape = (cond.shape[0], spec.horizon, spec.h_dim)
    x = torch.randn(shape, generator=generator, device=cond.device, dtype=cond.dtype)
    steps = scheduler.timesteps
    for t in steps[: len(steps) - final_step]:
        eps = denoiser(x, t, cond)
        x = scheduler.step(eps, t, x, generator=generator).prev_sample
    return x


def reference_draws(model, frames: torch.Tensor, n: int, generator: torch.Generator, steps: tuple) -> dict:
    """{step: (n, B, S, h_dim)} normalized draws of the reference loop, H^1 and H^0 from the same chains (H^0 is the
    last denoising step applied to H^1); steps (0,) or (0, 1). The accelerated draws (aermani.accel.sampler)
    reproduce these for the same generator."""
    if steps == (0,):
        return {0: model.sample(frames, n, generator)}
    h1 = model.sample(frames, n, generator, final_step=1)
    x = h1.reshape(-1, *h1.shape[2:])
    t = model.scheduler.timesteps[-1]
    eps = model.denoiser(x, t, model.condition(frames).repeat(n, 1))
    h0 = model.scheduler.step(eps, t, x, generator=generator).prev_sample
    return {0: h0.view_as(h1), 1: h1}


class StateDiffusion(_DiffusionResidual):
    """DroneDiffusion baseline: condition (zeta_t, tau_{t-1}) only."""

    name = "diffusion"


class RegimeDiffusion(_DiffusionResidual):
    """The method: condition (zeta_t, tau_{t-1}, r_t), r_t from the TCN regime encoder."""

    name = "regime_diffusion"
    uses_encoder = True
    config_class = RegimeDiffusionConfig

    def __init__(self, spec: WindowSpec, config: RegimeDiffusionConfig | None = None):
        config = config or RegimeDiffusionConfig()
        self._enc_args = dict(embed_dim=config.embed_dim, channels=config.encoder_channels, pool=config.encoder_pool)
        super().__init__(spec, config)

    def _build_encoder(self):
        return TCNEncoder(self.spec.frame_dim, **self._enc_args)
