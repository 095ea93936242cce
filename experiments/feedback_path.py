"""Feedback-path diagnosis: how strongly each model's H_hat follows the previous command it is fed, against physics.

    python -m experiments.feedback_path outputs/.../mlp/predictor outputs/.../regime/predictor
    python -m experiments.feedback_path --no-fly --windows 32 <run>/predictor [Hydra overrides, e.g. data.root=...]

In the closed loop the controller's command returns to the predictor one frame later as tau_{t-1}, so the model's
slope dH_hat/dtau_{t-1} is a loop gain. Physically H = tau - Mbar chi_ddot with chi_ddot = M^-1 (tau + ...), so the
slope of the true residual with respect to the command it holds is S = I - Mbar M^-1 (M: the simulated vehicle's
generalized mass matrix at that frame, from PyBullet, payload of the validation flight as a point mass at the grasp
point). Per checkpoint this prints, over windows of the validation flight, the diagonal of the model's slope (central
finite differences through its point prediction with common noise, in physical units) beside S's, and the
relative Frobenius distance ||J - S|| / ||S||. A control-affine model (model.config.residual=affine:
H_hat = a + B tau_t) states its slope outright: its row is B itself (physical units, at each window), marked "B",
against the same S (the slope of H in the command it holds: tau_t here). Then flies one cell with the guards (input
clip, 2 Hz H filter) and without them (``--no-fly`` skips it). Nothing here is fitted or tuned.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from aermani.conventions import euler_rate_matrix
from aermani.vehicle import arm_vehicle

ROOT = Path(__file__).resolve().parents[1]
CHI_DIM, MBAR = arm_vehicle().chi_dim, arm_vehicle().mbar_array  # the simulated arm's feedback path
TAU = slice(2 * CHI_DIM, 3 * CHI_DIM)  # tau_{t-1} in a frame
ROWS = ("x", "y", "z", "roll", "pitch", "yaw", "a1", "a2")


def model_slope(predictor, frames: np.ndarray, rel_step: float = 0.1) -> np.ndarray:
    """(N, 8, 8) dH_hat_t / dtau_{t-1} at the last frame of each window, physical units. Each perturbation is one
    predict_batch call over the same windows in the same order, so a sampler draws the same noise for both sides."""
    std = predictor.normalizer.frame_std.numpy().astype(np.float64)[TAU]
    J = np.zeros((len(frames), CHI_DIM, CHI_DIM))
    for r in range(CHI_DIM):
        h = rel_step * std[r]
        up, down = frames.copy(), frames.copy()
        up[:, -1, TAU.start + r] += h
        down[:, -1, TAU.start + r] -= h
        J[:, :, r] = (predictor.predict_batch(up) - predictor.predict_batch(down)) / (2 * h)
    return J


class VehicleMass:
    """Generalized mass matrix M(chi) of the simulated vehicle in the chi coordinates (world position, Z-Y-X Euler
    angles, joints), plus a point payload at the grasp point."""

    def __init__(self, sim_params=None, payload_kg: float = 0.0):
        from aermani.sim.params import SimParams
        from aermani.sim.vehicle import AerialManipulatorSim

        self.params = sim_params if isinstance(sim_params, SimParams) else SimParams.from_dict(sim_params)
        self.sim = AerialManipulatorSim(self.params, seed=0, gui=False)
        self.payload_kg = float(payload_kg)

    def close(self) -> None:
        self.sim.close()

    def _grasp_world(self, chi) -> np.ndarray:
        import pybullet as pb

        from aermani.sim.kinematics import end_effector_body

        a = self.params.arm
        e = np.array(end_effector_body(chi[6], chi[7], a.mount_offset, *a.link_lengths, a.gripper_length))
        R = np.array(pb.getMatrixFromQuaternion(pb.getQuaternionFromEuler(list(chi[3:6])))).reshape(3, 3)
        return chi[:3] + R @ e

    def __call__(self, chi) -> np.ndarray:
        import pybullet as pb

        chi = np.asarray(chi, float)
        # PyBullet's floating-base order is (body angular, body linear, joints); chi_dot maps to it by T.
        Mq = np.array(pb.calculateMassMatrix(self.sim.robot, [float(chi[6]), float(chi[7])],
                                             physicsClientId=self.sim.client))
        R = np.array(pb.getMatrixFromQuaternion(pb.getQuaternionFromEuler(list(chi[3:6])))).reshape(3, 3)
        T = np.zeros((CHI_DIM, CHI_DIM))
        T[0:3, 3:6] = euler_rate_matrix(chi[3], chi[4])
        T[3:6, 0:3] = R.T
        T[6:, 6:] = np.eye(2)
        M = T.T @ Mq @ T
        if self.payload_kg > 0:
            Jp = np.zeros((3, CHI_DIM))
            for i in range(CHI_DIM):
                d = np.zeros(CHI_DIM)
                d[i] = 1e-6
                Jp[:, i] = (self._grasp_world(chi + d) - self._grasp_world(chi - d)) / 2e-6
            M = M + self.payload_kg * Jp.T @ Jp
        return M


def learned_slope(predictor, frames: np.ndarray) -> np.ndarray:
    """(N, 8, 8): a control-affine model's B (physical), else the finite-difference slope in tau_(t-1)."""
    if getattr(predictor, "affine", False):
        return predictor.affine_terms(frames)[1]
    return model_slope(predictor, frames)


def physical_slope(mass: VehicleMass, chis: np.ndarray) -> np.ndarray:
    """(N, 8, 8) I - Mbar M(chi)^-1 at each state."""
    return np.stack([np.eye(CHI_DIM) - np.diag(MBAR) @ np.linalg.inv(mass(c)) for c in chis])


def slope_report(J: np.ndarray, S: np.ndarray) -> dict:
    """Mean diagonal of each slope and the relative Frobenius distance (mean over windows); the median condition
    number and smallest singular value of I - J and of I - S (what a control-affine command's solve inverts)."""
    dist = np.linalg.norm(J - S, axis=(1, 2)) / np.linalg.norm(S, axis=(1, 2))
    sv = lambda X: np.linalg.svd(np.eye(X.shape[-1]) - X, compute_uv=False)  # noqa: E731
    sj, ss = sv(J), sv(S)
    return {"model_diag": np.mean(np.diagonal(J, axis1=1, axis2=2), 0),
            "physical_diag": np.mean(np.diagonal(S, axis1=1, axis2=2), 0), "rel_dist": float(np.mean(dist)),
            "cond": float(np.median(sj[:, 0] / sj[:, -1])), "sv_min": float(np.median(sj[:, -1])),
            "physical_cond": float(np.median(ss[:, 0] / ss[:, -1])), "physical_sv_min": float(np.median(ss[:, -1]))}


def _compose(overrides: list[str]):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(ROOT / "conf"), version_base=None):
        return compose("eval", overrides=["eval=closed_loop", *overrides])


def validation_windows(cfg, spec, n: int) -> np.ndarray:
    """n evenly spaced physical windows (n, L+1, 24) of the validation flight."""
    from omegaconf import OmegaConf

    from aermani.data.datamodule import FlightDataModule

    dm = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True), spec)
    frames, _ = dm.validation_flight_windows()
    return frames[np.linspace(0, len(frames) - 1, min(n, len(frames))).astype(int)]


def fly(cfg, ckpt: str, guards: bool, trials: int, payload_g: float, speed: float) -> tuple[float, int]:
    """(RMSE mean [m], failures) of one cell flown with the guards of conf/eval/closed_loop.yaml or without
    the input clip and the H filter."""
    from aermani.eval.evaluate import closed_loop_config
    from aermani.eval.closed_loop import run_closed_loop
    from aermani.eval.metrics import cell_name

    cl = closed_loop_config(cfg)
    cl.update(trials=trials, payloads_g=[payload_g], speeds=[speed], plots=False)
    if not guards:
        cl.update(h_filter_hz=None, predictor={**cl["predictor"], "clip_frames_std": None})
    m = run_closed_loop(cl, predictor=ckpt)
    key = f"closed_loop/{cell_name(payload_g, speed)}"
    return m[f"{key}/rmse_mean"], m[f"{key}/failures"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("ckpts", nargs="+", help="artifacts (a run's predictor), then any Hydra overrides (key=value)")
    ap.add_argument("--windows", type=int, default=64, help="validation-flight windows the slope is averaged over")
    ap.add_argument("--no-fly", action="store_true", help="only the slopes, no closed-loop flights")
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--cell", type=float, nargs=2, default=[300.0, 0.5], metavar=("PAYLOAD_G", "SPEED"))
    a = ap.parse_intermixed_args(argv)
    ckpts = [c for c in a.ckpts if "=" not in c]
    cfg = _compose([c for c in a.ckpts if "=" in c])
    from omegaconf import OmegaConf

    from aermani.runtime.batch import BatchPredictor

    payload_kg = float(cfg.data.validation.payload_g) / 1000.0
    mass = VehicleMass(OmegaConf.to_container(cfg.sim, resolve=True), payload_kg)
    print(f"slope dH/dtau_(t-1), diagonal, mean over {a.windows} validation windows ({payload_kg * 1e3:g} g payload)")
    print(f"{'model':<22} " + " ".join(f"{r:>7}" for r in ROWS) + f" {'|J-S|/|S|':>10}  closed loop {a.cell}")
    try:
        for ckpt in ckpts:
            pred = BatchPredictor(ckpt, seed=int(cfg.seed))
            frames = validation_windows(cfg, pred.artifact.spec, a.windows)
            rep = slope_report(learned_slope(pred, frames), physical_slope(mass, frames[:, -1, :CHI_DIM]))
            fly_txt = ""
            if not a.no_fly:
                (e_on, f_on), (e_off, f_off) = (fly(cfg, ckpt, g, a.trials, *a.cell) for g in (True, False))
                fly_txt = f"guards {e_on:.3f} m ({f_on} fail), none {e_off:.3f} m ({f_off} fail)"
            folder, name = Path(ckpt).parent.name, pred.artifact.model_name
            name = folder if name in folder else name  # the run's name tells linear_frame_s0 from linear_window_s0
            name = f"{name} (B)" if pred.affine else name
            print(f"{name:<22} " + " ".join(f"{v:>7.3f}" for v in rep["model_diag"]) + f" {rep['rel_dist']:>10.2f}  "
                  + fly_txt)
            if pred.affine:  # what the controller's solve (I - B) tau = v + a inverts
                print(f"{'':<22} I - B: median cond {rep['cond']:.3g}, median smallest singular value "
                      f"{rep['sv_min']:.3g} (physics: {rep['physical_cond']:.3g}, {rep['physical_sv_min']:.3g})")
        print(f"{'physics I - Mbar M^-1':<22} " + " ".join(f"{v:>7.3f}" for v in rep["physical_diag"]))
    finally:
        mass.close()


if __name__ == "__main__":
    main()
