"""'mbac': model-based actor-critic: Algorithm 1 on imagined trials in a model learned by least squares.

After every real trial (which learns as Algorithm 1 does):
1. The trial's transitions join the model's least-squares statistics and the model is
   refitted (rl/kernel/learned_model.py: linear plus coarse RBF features of the observation,
   affine in u). Before the refit, the old model's one-step error on this new trial is
   recorded (`model_error`): a prediction error on data it has not seen.
2. `imagined_trials` trials run in the model, from the task's start state or (a fraction
   `visited_starts` of them) from a state of the last real trial (the model's input filters as
   they were there; the learner's own `input_memory` at zero, as at any trial's start: resuming
   it too was measured and not kept: docs/mbac.md), with Algorithm 1's own
   updates and exploration; each is cut where the model leaves its trust box. The reward
   is the task's reward of the predicted observation: without an encoder it is a known
   function of what the model predicts, so no reward model is needed.

On a code (train-ac --encoder) the model lives in the code's space (it predicts the code's
change), and the reward's true-state variables are read from the predicted code by a
least-squares decoder on the model's own features, fitted on the real trials' (code, state)
pairs (rl/kernel/learned_model.py). Why a learned decoder rather than the auto-encoder's: it is
fitted on exactly the states the learner visits, costs one more solve, and runs in the
compiled trial without the network.

Why Algorithm 1's updates rather than MLAC's actor in imagination: imagined trials are
cheap, so the plain exploration gradient, which needs many trials but no model gradient,
is affordable, and the same updates run in real and imagined trials (one kernel). MLAC's
actor through this model is `imagined_actor = "lookahead"` (rl/kernel/model_lookahead.py): its
direction is only as good as the critic's slope, which Algorithm 1's actor never reads
(what it reached on the tuning seeds: docs/mbac.md).

With `linear_start`, after each real trial's imagined trials a saturated linear feedback of the
observation and input memory is searched in the model (Nelder-Mead on its imagined greedy
return, rl/learners/mbac/linear_start.py) and replaces the actor, as its value at each centre, where the model
rates it above the actor; only once a real trial has held the link upright for a while, so the
model has seen balancing; the next real trial tests each design before the policy may take it.
With `linear_upright` the designs use a second least-squares model of the upright transitions
only (the full model's linear part is pulled by the falls, most of its data). Why: Algorithm 1's
actor can settle on a rolling equilibrium on the link-only task that a global search over this
small class steps over (rl/learners/mbac/linear_start.py).

Counting: every real trial is a trial; imagined trials cost seconds, reported as
`imagined_trials` and `imagined_seconds` in each trial's metrics.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from segctl.rl.learners import BetweenTrials, Learner, register
from segctl.rl.learners.mbac.mbac_options import MbacOptions

if TYPE_CHECKING:
    from segctl.config import TrainAcConfig
    from segctl.memory import Need
    from segctl.rl.kernel.actor_critic import ActorCritic
    from segctl.rl.kernel.features import RbfGrid


def options(config: TrainAcConfig) -> MbacOptions:
    parsed = LEARNER.parsed_options(config)
    assert isinstance(parsed, MbacOptions)
    return parsed


def modelled_dims(config: TrainAcConfig) -> int:
    """How many variables the model predicts: the observed ones, or the code's (never the input memory,
    which the learner computes itself)."""
    if options(config).model_space == "observed":
        return len(config.observed)
    return len(config.features.counts) - len(config.input_memory)


def model_grid(config: TrainAcConfig, learner_grid: RbfGrid) -> RbfGrid:
    """The model's own coarse grid over `model_ranges` or the learner's feature ranges (std = one spacing)."""
    from segctl.rl.kernel.features import RbfGrid
    from segctl.rl.training import auto_widths

    opts = options(config)
    if opts.model_ranges is not None:
        lows, highs = [low for low, _ in opts.model_ranges], [high for _, high in opts.model_ranges]
    else:
        dims = modelled_dims(config)
        lows, highs = [float(low) for low in learner_grid.lows[:dims]], [float(high) for high in learner_grid.highs[:dims]]
    counts = [opts.model_counts] * len(lows)
    return RbfGrid.build(lows, highs, counts, auto_widths(lows, highs, counts, 1.0), [opts.model_active] * len(lows))


def model_size(config: TrainAcConfig) -> tuple[int, int]:
    """(len(psi), the model's variables: the observed ones, or the code's)."""
    from segctl.rl.kernel.learned_model import model_rows

    opts = options(config)
    dims = modelled_dims(config)
    hidden = len(opts.input_filters) + (dims if opts.history else 0)
    return model_rows(dims, hidden, opts.model_counts ** dims), dims


def identifies(config: TrainAcConfig) -> bool:
    """Whether mbac keeps the identification recipe's linear model (`linear_lqr`, `wheel_integral`)."""
    opts = options(config)
    return (opts.linear_start and opts.linear_lqr) or opts.wheel_integral > 0


def profiled(config: TrainAcConfig) -> bool:
    """Whether the dead zone's band is profiled over candidates (`dead_zone_estimate = "profile"` or
    `"trial-profile"`)."""
    opts = options(config)
    return opts.compensate_dead_zone and opts.dead_zone_estimate != "breaks"


def arrays(config: TrainAcConfig) -> dict[str, tuple[int, ...]]:
    from segctl.rl.learners.mbac.dead_zone import statistics_shapes

    rows, dims = model_size(config)
    observed = len(config.observed)
    breaks = len(options(config).input_breaks)
    columns = 2 * rows + breaks  # z = (psi, u psi, the input breaks' clipped inputs)
    return {"mbac_gram": (columns, columns), "mbac_cross": (columns, dims), "mbac_weights": (rows + breaks, dims, 2),
            "mbac_low": (dims,), "mbac_high": (dims,), "mbac_transitions": (1,),
            # with compensate_dead_zone only: (band, width) of the inverse in front of the motor
            **({"input_compensation": (2,)} if options(config).compensate_dead_zone else {}),
            # with dead_zone_estimate = "profile": every candidate band's least-squares statistics;
            # "trial-profile": every candidate band's residuals over the trials' own fits
            **(statistics_shapes(options(config).dead_zone_estimate, dims) if profiled(config) else {}),
            # on a code only: the decoder of the reward's variables (zeros and unused otherwise)
            "mbac_decoder_cross": (rows, observed), "mbac_decoder": (rows, observed),
            # with actor_average only: the averaged actor and how many imagined trials it has seen
            **({"policy_actor": (config.features.size,), "mbac_averaged": (1,)}
               if options(config).actor_average else {}),
            # with linear_start only: the last design's gains (the next search starts from them); ready: a
            # learning trial has held the link up; pending: the last design awaits its real trial, and the
            # fallback is the actor it replaced; confirmed: the gains of the last design that held; the
            # upright model's least-squares statistics with linear_upright
            **({"mbac_linear_gains": (len(config.features.counts),), "mbac_linear_ready": (1,),
                "mbac_linear_pending": (1,), "mbac_linear_fallback": (config.features.size,),
                "mbac_linear_confirmed": (len(config.features.counts),), "policy_actor": (config.features.size,),
                # with linear_confirm_cost: the cost of the trial that confirmed the last design
                **({"mbac_linear_confirmed_cost": (1,)} if options(config).linear_confirm_cost else {}),
                # with linear_lqr_patience: how many times the identified LQR has been taken for a test
                **({"mbac_linear_lqr_tests": (1,)} if options(config).linear_lqr_patience else {}),
                **({"mbac_upright_gram": (columns, columns), "mbac_upright_cross": (columns, dims)}
                   if options(config).linear_upright else {}),
                }
               if options(config).linear_start else {}),
            # with linear_lqr or wheel_integral: the least-squares statistics of the identified linear model
            **({"mbac_identified_gram": (observed + 1, observed + 1), "mbac_identified_cross": (observed + 1, observed)}
               if identifies(config) else {}),
            # with wheel_integral only: g of the integral action on the wheel
            **({"wheel_integral": (1,)} if options(config).wheel_integral else {})}


def check(config: TrainAcConfig) -> None:
    opts = options(config)
    dims = modelled_dims(config)
    if opts.model_ranges is not None:
        if len(opts.model_ranges) != dims:
            raise ValueError(f"learner.model_ranges needs {dims} [low, high] pairs, one per modelled variable; "
                             f"got {len(opts.model_ranges)}")
        if not all(low < high for low, high in opts.model_ranges):
            raise ValueError(f"learner.model_ranges must have low < high, got {opts.model_ranges}")
    if opts.compensate_dead_zone and opts.dead_zone_estimate == "breaks" and not opts.input_breaks:
        raise ValueError("learner.compensate_dead_zone reads the dead zone off the model's input breaks; set "
                         "learner.input_breaks (or learner.dead_zone_estimate = 'profile')")
    if opts.compensation_margin != 1.0 and not opts.compensate_dead_zone:
        raise ValueError("learner.compensation_margin scales compensate_dead_zone's band; set "
                         "learner.compensate_dead_zone = true")
    if opts.dead_zone_estimate != "breaks" and not opts.compensate_dead_zone:
        raise ValueError("learner.dead_zone_estimate is for compensate_dead_zone; set learner.compensate_dead_zone = true")
    if profiled(config) and (config.observed[0] != "alpha" or config.features.ranges == "auto"):
        raise ValueError(f"learner.dead_zone_estimate = '{opts.dead_zone_estimate}' fits the observed transitions "
                         "near the upright: alpha must be the first observed variable, and it does not run on a code")
    if opts.compensate_dead_zone and opts.imagined_actor == "lookahead":
        raise ValueError("learner.compensate_dead_zone is not in the lookahead actor's gradient "
                         "(learner.imagined_actor); use the exploration actor with it")
    if opts.actor_average and not opts.imagined_trials:
        raise ValueError("learner.actor_average averages the actor over imagined trials; set learner.imagined_trials")
    if opts.identified_wheel_angle != "fitted" and ("beta" not in config.observed or not identifies(config)):
        raise ValueError("learner.identified_wheel_angle = 'kinematic' is the identified model's column for the "
                         "wheel's angle: beta must be observed, with learner.linear_lqr or learner.wheel_integral")
    if opts.linear_lqr_search and not opts.linear_lqr:
        raise ValueError("learner.linear_lqr_search weighs a searched design against the identified LQR: set "
                         "learner.linear_lqr = true")
    if opts.linear_lqr_patience and not opts.linear_lqr:
        raise ValueError("learner.linear_lqr_patience counts the identified LQR's failed tests: set "
                         "learner.linear_lqr = true")
    if opts.linear_lqr and config.observed[0] != "alpha":
        raise ValueError("learner.linear_lqr fits the transitions near the upright: alpha must be the first observed variable")
    if opts.wheel_integral and ("beta_dot" not in config.observed or config.observed[0] != "alpha"
                                or config.features.ranges == "auto"):
        raise ValueError("learner.wheel_integral sums the measured wheel rate and fits the transitions near the "
                         "upright: beta_dot must be observed, alpha first, and it does not run on a code")
    if opts.linear_start and config.features.ranges == "auto":
        raise ValueError("learner.linear_start designs a feedback of the observed variables; it does not run on a code")
    if opts.linear_upright and (not opts.linear_start or config.observed[0] != "alpha"):
        raise ValueError("learner.linear_upright is for linear_start, with alpha the first observed variable")
    if opts.model_link_angle == "filtered" and not config.link_angle_filter:
        raise ValueError("learner.model_link_angle = 'filtered' fits the model on the angle through the policy's "
                         "filter: set link_angle_filter above 0")
    if not opts.linear_start and (opts.linear_test != "learning" or not opts.linear_after_hold
                                  or opts.linear_centres != "saturated" or opts.linear_policy != "tested"
                                  or opts.linear_lqr or opts.linear_confirm_cost
                                  or opts.linear_design_weights is not None):
        raise ValueError("learner.linear_test, learner.linear_after_hold, learner.linear_centres, "
                         "learner.linear_policy, learner.linear_lqr, learner.linear_confirm_cost and "
                         "learner.linear_design_weights are for linear_start; set learner.linear_start = true")
    if opts.linear_design_weights is not None and len(opts.linear_design_weights) != len(config.observed):
        raise ValueError(f"learner.linear_design_weights is one weight per observed variable ({len(config.observed)}: "
                         f"{', '.join(config.observed)}), got {len(opts.linear_design_weights)}")
    if opts.linear_start and opts.actor_average:
        raise ValueError("learner.linear_start and learner.actor_average both choose the policy; set one of them")
    if opts.imagined_actor == "lookahead" and opts.input_breaks:
        raise ValueError("learner.input_breaks is not in the lookahead actor's gradient (learner.imagined_actor); "
                         "use the exploration actor with it")
    if opts.imagined_actor == "lookahead" and config.learning.actor_lag > 0:
        raise ValueError("learning.actor_lag is for the exploration actor; the lookahead actor of imagined trials "
                         "(learner.imagined_actor) does not use it")
    if opts.imagined_actor == "lookahead" and config.features.ranges == "auto":
        raise ValueError("learner.imagined_actor = 'lookahead' needs the observed variables: its gradient does not "
                         "pass through an encoder")
    if opts.model_space == "observed" and config.features.ranges == "auto" and opts.model_ranges is None:
        raise ValueError("learner.model_space = 'observed' on a code needs learner.model_ranges (the observed "
                         "variables' ranges; the features' ranges are the code's)")


def check_on_code(config: TrainAcConfig) -> None:
    """What cannot run on a code (`--encoder`), whatever way the features' ranges were written: `check`
    sees only the config, where 'auto' ranges are the one sign of a code."""
    opts = options(config)
    if opts.linear_start:
        raise ValueError("learner.linear_start designs a feedback of the observed variables; it does not run on a code")
    if opts.wheel_integral:
        raise ValueError("learner.wheel_integral sums the measured wheel rate; it does not run on a code")
    if profiled(config):
        raise ValueError(f"learner.dead_zone_estimate = '{opts.dead_zone_estimate}' fits the observed transitions "
                         "near the upright; it does not run on a code")
    if opts.imagined_actor == "lookahead":
        raise ValueError("learner.imagined_actor = 'lookahead' needs the observed variables: its gradient does not "
                         "pass through an encoder")
    if opts.model_link_angle == "filtered":
        raise ValueError("learner.model_link_angle = 'filtered' refilters the observed link angle; it does not run "
                         "on a code")
    if opts.model_space == "observed" and opts.model_ranges is None:
        raise ValueError("learner.model_space = 'observed' on a code needs learner.model_ranges (the observed "
                         "variables' ranges; the features' ranges are the code's)")


def memory(config: TrainAcConfig) -> list[Need]:
    from segctl.memory import FLOAT, Need

    rows, dims = model_size(config)
    steps = int(round(config.trial.duration / config.trial.sample_time))
    return [Need("learner.model_counts (mbac's least squares)", (3.0 * 4 * rows * rows + 2 * steps * 2 * rows) * FLOAT,
                 f"{2 * rows:.3g} least-squares columns")]


def refit(
    store: dict[str, Any], rows: Any, targets: Any, observations: Any, ridge: float, decoded: Any = None,
    breaks: int = 0,
) -> dict[str, Any]:
    """Add a real trial to the least-squares statistics and the trust box, and solve again; the old
    model's one-step error on the trial (before it has seen it) as the metric `model_error`. On a
    code, `decoded` holds the reward's variables of the trial's states x_0 .. x_{N-1}, for the decoder."""
    import numpy as np

    from segctl.rl.kernel.learned_model import accumulate, decoder_weights, least_squares_weights, one_step_error

    metrics: dict[str, Any] = {}
    if store["mbac_transitions"][0] > 0:
        metrics["model_error"] = one_step_error(store["mbac_weights"], rows, targets)
        store["mbac_low"][:] = np.minimum(store["mbac_low"], observations.min(axis=0))
        store["mbac_high"][:] = np.maximum(store["mbac_high"], observations.max(axis=0))
    else:
        store["mbac_low"][:] = observations.min(axis=0)
        store["mbac_high"][:] = observations.max(axis=0)
    accumulate(store["mbac_gram"], store["mbac_cross"], rows, targets)
    store["mbac_transitions"][0] += rows.shape[0]
    store["mbac_weights"][:] = least_squares_weights(store["mbac_gram"], store["mbac_cross"], ridge, breaks)
    if decoded is not None:
        m = store["mbac_decoder"].shape[0]
        store["mbac_decoder_cross"] += rows[:, :m].T @ decoded
        store["mbac_decoder"][:] = decoder_weights(store["mbac_gram"], store["mbac_decoder_cross"], ridge)
    return metrics


def average_actor(average: Any, actor: Any, count: Any, weight: float) -> None:
    """Polyak averaging (Polyak and Juditsky 1992) of the actor, in place: average += w (actor - average)
    with w = max(weight, 1 / (n + 1)) after the n-th trial so far, so the first 1 / weight trials give their
    plain mean and later ones an exponential average. Why: with a constant actor rate the learning actor
    keeps moving with each imagined trial's noise; the average is the policy those trials agree on."""
    step = max(weight, 1.0 / (count[0] + 1.0))
    average += step * (actor - average)
    count[0] += 1


def delayed_inputs(inputs: Any, delay: int) -> Any:
    """u_{k - delay} for k = 0 .. N - 1, zero before the trial: the inputs a delayed motor acted on."""
    import numpy as np

    if delay == 0:
        return inputs
    return np.concatenate([np.zeros(min(delay, inputs.shape[0])), inputs[:-delay]])


def between_trials(interval: BetweenTrials) -> dict[str, Any]:
    """Refit the model on every real transition so far, then learn from imagined trials in it."""
    import numpy as np

    from segctl.rl.kernel.actor_critic import learner_observations
    from segctl.rl.kernel.learned_model import LearnedModel, observed_variables, trial_rows
    from segctl.rl.training import exploration_sequence
    from segctl.threads import single_blas_thread

    started = time.perf_counter()
    config, learner, trial = interval.config, interval.learner, interval.trial
    opts = options(config)
    store = learner.arrays
    settings = learner.settings
    grid = model_grid(config, settings.grid)
    poles = np.array(opts.input_filters, dtype=np.float64)
    breaks = np.array(opts.input_breaks, dtype=np.float64)
    sensed = trial.sensed  # what the sensors reported, or with model_link_angle the angle through the policy's filter
    if opts.model_link_angle == "filtered":
        from segctl.rl.kernel.link_filter import filtered_link_angles

        sensed = filtered_link_angles(trial.sensed, config.link_angle_filter, settings.sample_time)
    observed = observed_variables(sensed, settings.observed_indices)
    coded = settings.encoder.enabled and opts.model_space == "code"
    if coded:  # the model lives in the code's space; the decoder reads the reward's variables from it
        variables, periodic = learner_observations(trial.sensed, settings), np.zeros(grid.dimensions, dtype=np.bool_)
    else:
        variables, periodic = observed, settings.observed_indices == 0
    acted = delayed_inputs(trial.inputs, opts.model_delay)  # what the motor got (rest before the trial)
    observations, hidden, rows, targets = trial_rows(variables, acted, periodic, grid, poles, opts.history, breaks)
    with single_blas_thread():  # the same numbers under a sweep's worker as alone (segctl/threads.py)
        metrics = refit(store, rows, targets, observations, opts.ridge, observed[:-1] if coded else None,
                        breaks.shape[0])
    span = store["mbac_high"] - store["mbac_low"]
    decoder = store["mbac_decoder"] if coded else np.zeros((0, len(settings.observed_indices)))
    model = LearnedModel(store["mbac_weights"], grid.record(), store["mbac_low"] - opts.trust_margin * span,
                         store["mbac_high"] + opts.trust_margin * span, poles, np.zeros(hidden.shape[1]), decoder,
                         breaks)

    if opts.compensate_dead_zone:  # the imagined trials, designs and the next real trial command through it
        from segctl.rl.learners.mbac import dead_zone

        u_max = settings.plant().u_max
        if opts.dead_zone_estimate == "profile":
            dead_zone.add_to_profile(store, observations, acted, u_max)
            band = dead_zone.profiled_dead_zone(store, u_max)
        elif opts.dead_zone_estimate == "trial-profile":
            dead_zone.add_trial_to_profile(store, observations, acted, u_max)
            band = dead_zone.trial_profiled_dead_zone(store, u_max)
        else:
            band = dead_zone.implied_dead_zone(model, settings.plant())
        store["input_compensation"][:] = (band * opts.compensation_margin, opts.compensation_width)
        metrics["compensation_band"] = float(store["input_compensation"][0])
    if identifies(config):  # the identification recipe's data: the observed variables and the input that acted
        from segctl.rl.learners.mbac.linear_start import identified_wheel_integral, identify, kinematic_wheel_angle

        identify(store["mbac_identified_gram"], store["mbac_identified_cross"], observations, acted)
        if opts.wheel_integral:  # the imagined trials, designs and the next real trial act with it
            store["wheel_integral"][0] = identified_wheel_integral(
                store["mbac_identified_gram"], store["mbac_identified_cross"], settings.plant(), opts.model_delay,
                opts.wheel_integral, kinematic_wheel_angle(settings.plant(), opts.identified_wheel_angle == "kinematic"))
            metrics["wheel_integral"] = float(store["wheel_integral"][0])
    if opts.linear_start:
        from segctl.rl.learners.mbac.linear import choose_policy, confirm_linear, start_linear, upright_model

        metrics.update(confirm_linear(interval))
    steps = opts.imagined_steps or settings.steps
    start_state = np.array(config.trial.start_state)
    imagined_returns, imagined_steps = [], 0
    for _ in range(opts.imagined_trials):
        if interval.rng.random() < opts.visited_starts:
            k = interval.rng.integers(0, sensed.shape[0])
            start, started_model = sensed[k], model._replace(hidden_start=hidden[k])
        else:
            start, started_model = start_state, model
        exploration = exploration_sequence(config.learning, interval.trials_done, steps, interval.rng)
        imagined = learner.imagined_trial(started_model, start, exploration, opts.imagined_actor == "lookahead",
                                          delay=opts.model_delay)
        if imagined.failed_step:
            raise FloatingPointError(f"non-finite values in an imagined trial after trial {interval.trials_done}")
        imagined_returns.append(imagined.total_reward)
        imagined_steps += imagined.rewards.shape[0]
        if opts.actor_average:
            average_actor(store["policy_actor"], learner.actor, store["mbac_averaged"], opts.actor_average)
    if opts.linear_start:
        design_model = upright_model(store, model, rows, targets, observations, opts) if opts.linear_upright else model
        metrics.update(start_linear(interval, design_model, start_state, opts))
        metrics.update(choose_policy(interval, design_model, start_state))
    metrics.update({"imagined_trials": opts.imagined_trials, "imagined_steps": imagined_steps,
                    "imagined_return": float(np.mean(imagined_returns)) if imagined_returns else None,
                    "imagined_seconds": time.perf_counter() - started})
    return metrics


def exploration_scale(learner: ActorCritic, config: TrainAcConfig) -> float:
    """`linear_test = "greedy"`: the real trial that tests a design awaiting its test runs without exploration."""
    opts = options(config)
    testing = opts.linear_start and opts.linear_test == "greedy" and learner.arrays["mbac_linear_pending"][0]
    return 0.0 if testing else 1.0


LEARNER = register(Learner(
    name="mbac",
    description="model-based actor-critic: Algorithm 1 on imagined trials in a least-squares model ([learner])",
    colour="tab:red",
    options=MbacOptions,
    arrays=arrays,
    check=check,
    check_on_code=check_on_code,
    memory=memory,
    between_trials=between_trials,
    exploration_scale=exploration_scale,
))
