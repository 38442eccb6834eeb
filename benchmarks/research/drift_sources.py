"""Where the learned policies' 60-s drift on the realistic plant comes from, and what would remove it: each
train-ac run's final policy in a store, changed only at evaluation, over a minute on evaluate's 20 draws.

    .venv/bin/segctl train-ac --config configs/mbac-full-realistic-linear.toml --seeds 10-12   # tuning seeds
    .venv/bin/python benchmarks/research/drift_sources.py runs/ dither          # a few minutes per study
    .venv/bin/python benchmarks/research/drift_sources.py runs/ identified-estimate --process-scale 100

The studies:
- `dither`: a square wave of amplitude a added to the command (+a, -a on alternate samples). Over two
  samples dz(u + a) + dz(u - a) = 2 u wherever |u| <= a - D: it linearises a dead zone of any band up to
  a - |u| with no estimate of the band (with the learned inverse removed, and on top of it).
- `draw-band`: the inverse with each draw's true band (times k): what an inverse that adapted to the draw
  within the episode could reach at best.
- `exact-estimate`: the policy acting on the observer LQR's steady-state Kalman estimate (the exact model,
  the delay known) instead of the raw measurements, with the learned band and with the draw's; the filter
  predicting with the policy's input before the inverse (what acts where the inverse is right) or with the
  command (as a model fitted to the commands would).
- `identified-estimate`: the same filter built from the model the learner identified from its own real
  transitions near the upright (y+ = A y + b u_{k-d}; the checkpoint's statistics), the sensors' variances
  from the plant's specification (a datasheet's, not the draw's); `--process-scale` multiplies its process
  covariance (larger trusts the sensors more, the model less).
Results: benchmarks/results/realistic-full/drift-sources.txt, benchmarks/results/realistic/drift-sources.txt.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import segctl  # noqa: F401  (first: its CPU profile is set before numpy loads; segctl/cpu_profile.py)
import numpy as np

import segctl.evaluation as evaluation
from segctl.config import EvaluateConfig, TrainAcConfig, validate_config
from segctl.rl.kernel.input_compensation import compensated_input
from segctl.rl.kernel.learned_model import filter_input
from segctl.rl.kernel.wheel_integral import integral_input
from segctl.rl.learners.mbac.linear_start import identified_model
from segctl.rl.policies.policy import ObserverLqrPolicy, RbfPolicy, load_policy
from segctl.segway.angles import with_wrapped_link_angle
from segctl.segway.control import kalman_gain
from segctl.segway.parameters import STATE_NAMES
from segctl.segway.plant import sensor_variances

DITHERS = [(0.0, 0.12), (0.0, 0.15), (0.0, 0.2), (None, 0.03), (None, 0.06)]  # (band, None: learned; amplitude)
COMPLEMENTARY = [0.8, 0.9, 0.95, 0.98]  # c of the link angle's complementary filter
COMPLEMENTARY_MARGINS = [(0.8, 1.25), (0.8, 1.5), (0.9, 1.25), (0.9, 1.5)]  # (c, the learned band times k)
DRAW_BANDS = [(1.0, None), (1.0, 0.01), (1.1, None), (0.9, None)]  # (k, width; None: the learned width)


class DrawWatch:
    """The evaluation's environment, kept as evaluate_policy makes it: a variant reads each draw's band from it."""

    env: Any = None

    @classmethod
    def install(cls) -> None:
        make = evaluation.env_for

        def env_for(*args: Any, **kwargs: Any) -> Any:
            cls.env = make(*args, **kwargs)
            return cls.env

        evaluation.env_for = env_for

    @classmethod
    def band(cls) -> float:
        return float(cls.env.draw.dead_band)


class Variant:
    """The learned policy with its command path changed: `command` takes the state the policy acts on and the
    measured state, and returns the command; `acted` (where set) sees each command sent."""

    def __init__(self, policy: RbfPolicy, draw_band: float | None = None, width: float | None = None,
                 dither: float = 0.0, band: float | None = None, estimator: "Estimator | ComplementaryLink | None" = None):
        self.policy, self.draw_band, self.dither, self.estimator = policy, draw_band, dither, estimator
        self.learned = policy.input_compensation.copy()
        self.width = self.learned[1] if width is None else width
        self.band = band

    def reset(self) -> None:
        self.policy.reset()
        band = self.learned[0] if self.band is None else self.band
        if self.draw_band is not None:
            band = DrawWatch.band() * self.draw_band
        self.policy.input_compensation = np.array([band, self.width])
        self.sign = 1.0
        if self.estimator is not None:
            self.estimator.reset()

    def input(self, measured: np.ndarray) -> float:
        policy = self.policy
        acting_on = measured if self.estimator is None else self.estimator.estimate_from(measured)
        u = policy.input_for(policy.observation(acting_on))
        filter_input(policy.memory, policy.input_memory, u)
        shaped = integral_input(u, policy.wheel_integral, policy.wheel_sum, policy.u_max) if policy.wheel_integral else u
        policy.wheel_sum += float(measured[3])  # the encoder's sum is the wheel's angle: on the measured rate
        command = float(compensated_input(shaped, policy.input_compensation, policy.u_max))
        if self.dither:
            self.sign = -self.sign
            command = float(np.clip(command + self.sign * self.dither, -policy.u_max, policy.u_max))
        if self.estimator is not None:
            self.estimator.predict(command if self.estimator.predicts_with_command else shaped)
        return command


class ComplementaryLink:
    """The link's angle as a balancing robot's complementary filter reads it: the gyro's rate integrated, pulled
    towards the noisy angle sensor with weight 1 - c per sample (a time constant of c dt / (1 - c)); no model."""

    def __init__(self, weight: float, sample_time: float):
        self.weight, self.sample_time = weight, sample_time
        self.reset()

    def reset(self) -> None:
        self.angle: float | None = None

    def estimate_from(self, measured: np.ndarray) -> np.ndarray:
        seen = with_wrapped_link_angle(measured)
        if self.angle is None:
            self.angle = float(seen[0])
        else:
            self.angle = self.weight * (self.angle + self.sample_time * float(seen[2])) + (1 - self.weight) * float(seen[0])
        seen[0] = self.angle
        return seen

    def predict(self, command: float) -> None:
        pass


class Estimator:
    """A steady-state Kalman filter of the observed variables, y+ = A y + b u_{k-d} (the command d samples
    before), current-estimate form; the first measurement is taken as it is."""

    def __init__(self, a: np.ndarray, b: np.ndarray, observed: list[int], filter_gain: np.ndarray, delay: int,
                 predicts_with_command: bool = True):
        self.a, self.b, self.observed, self.filter_gain, self.delay = a, b, observed, filter_gain, delay
        self.predicts_with_command = predicts_with_command  # else with the policy's input before the inverse
        self.reset()

    def reset(self) -> None:
        self.estimate, self.pending, self.started = np.zeros(len(self.observed)), np.zeros(self.delay), False

    def estimate_from(self, measured: np.ndarray) -> np.ndarray:
        y = with_wrapped_link_angle(measured)[self.observed]
        prior = self.estimate if self.started else y
        self.started = True
        self.estimate = prior + self.filter_gain @ (y - prior)
        full = np.zeros(4)
        full[self.observed] = self.estimate
        return full

    def predict(self, command: float) -> None:
        acted = command if self.delay == 0 else self.pending[-1]
        if self.delay:
            self.pending = np.concatenate([[command], self.pending[:-1]])
        self.estimate = self.a @ self.estimate + self.b * acted


def exact_estimator(config: TrainAcConfig, predicts_with_command: bool) -> Estimator:
    """The observer LQR's own filter (the exact linear model, the delay known), on every variable it keeps. Its
    model has no dead zone: what acts is the input before the inverse, where the inverse is right; with
    `predicts_with_command` it predicts with the command instead, as a model fitted to the commands would."""
    observer = ObserverLqrPolicy.design(config, config.plant)
    if len(observer.measured) != len(observer.kept):
        raise SystemExit("exact-estimate: the observer keeps a variable the policy does not observe")
    gain = np.empty_like(observer.filter_gain)  # its columns in the order of the kept variables, as y is read here
    gain[:, observer.measured] = observer.filter_gain
    return Estimator(observer.ad, observer.bd, list(observer.kept), gain, observer.delay, predicts_with_command)


def identified_estimator(config: TrainAcConfig, checkpoint: Path, process_scale: float) -> Estimator:
    """The filter of the learner's identified model (its checkpoint's least-squares statistics)."""
    arrays = np.load(checkpoint)
    kinematic = config.learner.get("identified_wheel_angle") == "kinematic" and "beta" in config.observed
    fitted = identified_model(arrays["mbac_identified_gram"], arrays["mbac_identified_cross"],
                              config.observed.index("beta") if kinematic else None)
    if fitted is None:
        raise SystemExit(f"{checkpoint}: the identified model is not determined")
    a, b = fitted
    observed = [STATE_NAMES.index(name) for name in config.observed]
    process = process_scale * (1e-6 * np.eye(len(observed)) + 1e-3 * np.outer(b, b))  # the observer LQR's, scaled
    variance = sensor_variances(config.plant, config.trial.sample_time)[observed] + 1e-8
    gain = kalman_gain(a, np.eye(len(observed)), process, np.diag(variance))
    return Estimator(a, b, observed, gain, config.plant.delay_samples(config.trial.sample_time))


def figures(config: TrainAcConfig, variant: Variant) -> str:
    check = EvaluateConfig(plant=config.plant, horizon=60.0, plant_draws=20, random_starts=0, seed=0)
    summary = evaluation.evaluation_summary(evaluation.evaluate_policy(check, config, variant).rows, 60.0)  # type: ignore[arg-type]
    return (f"held {summary['policy_held_fraction']:.2f}, {summary['median_return_ratio']:.3f}x, "
            f"wheel rate {summary['policy_drift_wheel_rate']:.3f}, angle {summary['policy_drift_wheel_angle']:.3f}")


def variants(study: str, policy: RbfPolicy, config: TrainAcConfig, run: Path, process_scale: float
             ) -> list[tuple[str, Variant]]:
    if study == "dither":
        return [("as learned", Variant(policy))] + [
            (f"inverse {'learned' if band is None else band}, dither {a}", Variant(policy, band=band, dither=a))
            for band, a in DITHERS]
    if study == "draw-band":
        return [(f"the draw's band x{k}, width {width or 'learned'}", Variant(policy, draw_band=k, width=width))
                for k, width in DRAW_BANDS]
    if study == "complementary":
        return [(f"link angle complementary, c = {c}", Variant(policy, estimator=ComplementaryLink(c, config.trial.sample_time)))
                for c in COMPLEMENTARY]
    if study == "complementary-margin":
        band = policy.input_compensation[0]
        return [(f"link angle complementary, c = {c}, the band x{k}",
                 Variant(policy, band=band * k, estimator=ComplementaryLink(c, config.trial.sample_time)))
                for c, k in COMPLEMENTARY_MARGINS]
    if study == "exact-estimate":
        studied = []
        for command in (False, True):
            predicted = "the command" if command else "the input before the inverse"
            for draw in (False, True):
                band = "the draw's band" if draw else "the learned band"
                studied.append((f"on the estimate (predicted with {predicted}), {band}",
                                Variant(policy, draw_band=1.0 if draw else None,
                                        estimator=exact_estimator(config, command))))
        return studied
    estimator = identified_estimator(config, run / "checkpoint.npz", process_scale)
    return [("on the estimate, the learned band", Variant(policy, estimator=estimator)),
            ("on the estimate, the draw's band", Variant(policy, draw_band=1.0, estimator=estimator))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("store", type=Path)
    parser.add_argument("study", choices=["dither", "draw-band", "exact-estimate", "identified-estimate", "complementary",
                                              "complementary-margin"])
    parser.add_argument("--runs", type=int, default=3, help="the store's first N train-ac runs")
    parser.add_argument("--process-scale", type=float, default=1.0)
    args = parser.parse_args()
    DrawWatch.install()
    print(f"{args.study}" + (f", process covariance x{args.process_scale:g}" if args.study == "identified-estimate"
                             else ""), flush=True)
    for run in sorted((args.store / "train-ac").iterdir())[: args.runs]:
        config = validate_config(TrainAcConfig, json.loads((run / "config.json").read_text()))
        policy = load_policy(run / "policy.npz")
        assert isinstance(policy, RbfPolicy)
        band, width = policy.input_compensation
        print(f"seed {config.seed}, learned inverse band {band:.3f}, width {width:.3f}", flush=True)
        for name, variant in variants(args.study, policy, config, run, args.process_scale):
            print(f"  {name}: {figures(config, variant)}", flush=True)


if __name__ == "__main__":
    main()
