"""The `[learner]` table of mbac (learning.algorithm = "mbac"): every option, its range and why it exists.

segctl/rl/learners/mbac/__init__.py says what the learner does with them; docs/learners.md lists them.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator

from segctl.schema import StrictModel


class MbacOptions(StrictModel):
    """The `[learner]` table of learning.algorithm = 'mbac'."""

    model_counts: int = Field(5, ge=1, le=50, description="RBF centres per observed variable in the model")
    model_active: int = Field(3, ge=1, le=16, description="model RBF centres used per variable at each state")
    ridge: float = Field(1e-3, gt=0, description="ridge of the least-squares fit")
    trust_margin: float = Field(0.1, ge=0, le=10, description="the trust box: the data's range widened by this "
                                "fraction of its span on each side")
    imagined_trials: int = Field(100, ge=0, le=1_000_000, description="imagined trials after each real trial")
    imagined_steps: int = Field(0, ge=0, le=1_000_000, description="steps of an imagined trial (0: a real trial's)")
    visited_starts: float = Field(0.5, ge=0, le=1, description="fraction of imagined trials that start from a "
                                  "state of the last real trial (the rest from trial.start_state)")
    model_space: Literal["code", "observed"] = Field(
        "code", description="with an encoder: model the code's change (and decode the reward's variables from it), "
        "or model the observed variables and encode the imagined state as a real one; without, the observed either way")
    model_ranges: list[Annotated[list[float], Field(min_length=2, max_length=2)]] | None = Field(
        None, description="[low, high] of the model's grid per modelled variable (default: the learner's feature "
        "ranges; needed for model_space = 'observed' with an encoder)")
    input_filters: list[float] = Field(default_factory=list, max_length=16,
                                       description="poles rho of first-order filters of u the model also reads "
                                       "(h+ = rho h + (1 - rho) u): a memory of what the inputs drove unobserved")

    history: bool = Field(False, description="the model also reads the observation's last change, x_k - x_{k-1}")
    input_breaks: list[float] = Field(default_factory=list, max_length=8, description="break points d_j (the "
                                      "input's units) of an odd piecewise-linear input map the model also fits, a "
                                      "term clip(u, -d_j, d_j) c_j each: room for a motor's dead zone, which the "
                                      "affine input term cannot hold (rl/kernel/learned_model.py)")
    compensate_dead_zone: bool = Field(False, description="a dead-zone inverse in front of the motor, its band read "
                                       "off the real trials as dead_zone_estimate says, after every real trial "
                                       "(rl/learners/mbac/dead_zone.py)")
    dead_zone_estimate: Literal["breaks", "profile", "trial-profile"] = Field(
        "breaks", description="how compensate_dead_zone reads the band: off the model's input breaks, or as the "
        "band whose linear model of the real transitions near the upright fits best, of 51 from 0 to u_max / 10, "
        "one model of every trial ('profile') or each real trial its own, for a plant drawn per trial "
        "('trial-profile') (rl/learners/mbac/dead_zone.py; needs alpha first)")
    compensation_width: float = Field(0.02, gt=0, le=100, description="the inverse's smoothing, in the input's "
                                      "units: command = sat(u + band tanh(u / width)) (rl/kernel/input_compensation.py)")
    compensation_margin: float = Field(1.0, ge=0.5, le=4.0, description="the inverse's band is the estimate times "
                                       "this: above 1, a band read a little short (each draw's own is unknown) "
                                       "leaves no dead zone for the wheel to creep in, at the cost of a small "
                                       "over-compensation (docs/realistic-plant.md)")
    wheel_integral: float = Field(0.0, ge=0, le=1e6, description="integral action on the wheel: the command is "
                                  "of u - g s, s the measured wheel rates summed, g from the LQR of the identified "
                                  "linear model widened by s with this weight on the wheel's angle, refitted after "
                                  "every real trial (rl/kernel/wheel_integral.py); 0: none. Needs beta_dot observed")
    model_delay: int = Field(0, ge=0, le=8, description="samples from a command to the motor (a plant's input "
                             "delay, as known): the model is fitted to the input that acted, and imagined trials "
                             "delay theirs as much")
    actor_average: float = Field(0.0, ge=0, le=1, description="Polyak weight: after each imagined trial the policy "
                                 "(greedy evaluations, policy.npz) moves this fraction toward the learning actor "
                                 "(a plain mean over the first 1 / weight trials); 0: the policy is the learning actor")

    linear_start: bool = Field(False, description="after each real trial's imagined trials, search a saturated "
                               "linear feedback of the observation and input memory in the model and give it to the "
                               "actor (as its value at each centre) where its model return beats the actor's "
                               "(rl/learners/mbac/linear_start.py; the observed variables only)")
    linear_restarts: int = Field(4, ge=0, le=100, description="random restarts of linear_start's Nelder-Mead search")
    linear_upright: float = Field(0.0, ge=0, le=3.2, description="linear_start designs in a model fitted only "
                                  "on transitions with |alpha| below this (rad), inside |alpha| <= it; 0: in mbac's "
                                  "own model")
    linear_noisy_trials: int = Field(0, ge=0, le=100, description="imagined trials with the next real trial's "
                                     "exploration noise that linear_start's design is scored on, beside the greedy one")
    linear_horizon: float = Field(0.0, ge=0, le=600, description="seconds of the model linear_start scores a "
                                  "design (and chooses the policy) over; 0: the trial's. A longer look sees what a "
                                  "minute costs: a wheel that rolls or is parked off zero")
    linear_test: Literal["learning", "greedy"] = Field(
        "learning", description="the real trial that tests a linear_start design: a learning trial with its "
        "exploration, or one without (the design alone; the critic and the model learn from it, the actor does not)")
    linear_centres: Literal["saturated", "linear"] = Field(
        "saturated", description="the actor's values at its centres for a linear_start design: sat(-k'c) (as "
        "before), or -k'c, whose interpolation is the design itself, sat(-k'x) (the first acts softer near "
        "saturation: rl/learners/mbac/linear_start.py)")
    linear_after_hold: bool = Field(True, description="linear_start designs only once a real trial held the link "
                                    "upright for a while; false: a design after every real trial from the first (the "
                                    "next real trial still tests it before the policy may take it)")
    linear_policy: Literal["tested", "untested", "held"] = Field(
        "tested", description="which linear_start designs the policy (greedy evaluations, policy.npz) may take: "
        "only one that held in a real trial, or a design as soon as the model rates it above the actor, as the "
        "identification recipe trusts its LQR (the next real trial still tests it; a failed test takes it back); "
        "'held': once a design has held, the last that did, not weighed against the actor in the model")

    linear_confirm_cost: float = Field(0.0, ge=0, le=1e6, description="a design's test trial confirms it only "
                                       "if, beside the link's test, its cost (minus its return) is at most this "
                                       "multiple of the trial's that confirmed the last design; 0: the link alone "
                                       "decides (a link held while the wheel runs away passes that test)")

    linear_design_weights: list[Annotated[float, Field(ge=0, le=1e6)]] | None = Field(
        None, max_length=4, description="Q (a diagonal, one per observed variable) that linear_start's designs are "
        "searched on and linear_lqr's LQR is designed with; default the reward's. Which design the actor and the "
        "policy take is still judged on the reward. Why: the model has no sensors, and in it a wheel angle the "
        "reward barely weighs may get a small gain; on a plant the link angle's offsets, times the link's gain "
        "over that one, park the wheel off zero")

    linear_lqr: bool = Field(False, description="until a linear_start design has held in a real trial, the design is "
                             "the LQR of a linear model identified by least squares on the real transitions near the "
                             "upright (the identification recipe's controller, rl/policies/sysid.py), not the "
                             "search's: a model of one falling trial rates every candidate alike")
    linear_lqr_search: bool = Field(False, description="with linear_lqr: until a design has held, search a design "
                                    "as well and take it where the model rates it above the identified LQR (a "
                                    "model of a few falling trials rates both alike, and the LQR goes first; an "
                                    "identified model can be wrong where the learned one already knows better). Measured, not used by "
                                    "any preset: a model of one or two trials can also rate the search's designs "
                                    "above a good LQR (docs/realistic-plant.md)")
    linear_lqr_patience: int = Field(0, ge=0, le=1000, description="with linear_lqr: after this many tests of the "
                                     "identified LQR have failed and no design has held, the search designs "
                                     "instead; 0: the LQR until a design holds (a wrong identified model's LQR can "
                                     "fail every test of a run)")
    identified_wheel_angle: Literal["fitted", "kinematic"] = Field(
        "fitted", description="the identified linear model's (linear_lqr, wheel_integral) column for the wheel's "
        "angle, beta: fitted as any variable's, or 'kinematic', what a wheel on flat ground is (no change depends "
        "on the angle, which moves by its own change only), one parameter fewer a row (needs beta observed)")

    model_link_angle: Literal["sensed", "filtered"] = Field(
        "sensed", description="the link angle in the model's data (its fits, its trust box, the starts of "
        "imagined trials): what the sensor reported, or 'filtered', the angle the policy reads through the "
        "config's link_angle_filter (rl/kernel/link_filter.py). Why: the sensor's noise is in both the "
        "regressors and the one-step changes the least squares fits, which biases it (errors in variables); "
        "through the filter the model learns the dynamics of what the policy acts on")

    imagined_actor: Literal["exploration", "lookahead"] = Field(
        "exploration", description="the actor's update in imagined trials: Algorithm 1's exploration gradient, or "
        "MLAC's lookahead gradient dQ/du through the model (rl/kernel/model_lookahead.py; not on a code)")

    @field_validator("input_breaks")
    @classmethod
    def _increasing(cls, breaks: list[float]) -> list[float]:
        if any(d <= 0.0 for d in breaks) or any(b <= a for a, b in zip(breaks, breaks[1:])):
            raise ValueError(f"input_breaks must be positive and increasing, got {breaks}")
        return breaks

    @field_validator("input_filters")
    @classmethod
    def _stable(cls, poles: list[float]) -> list[float]:
        if not all(0.0 <= rho < 1.0 for rho in poles):
            raise ValueError(f"input_filters must lie in [0, 1), got {poles}")
        return poles
