"""mbac's linear start (`learner.linear_start`): when a design runs, how a real trial tests it, and which
policy acts. The design itself (the compiled rollout in the model, the search, the centre values)
is rl/learners/mbac/linear_start.py; mbac's between-trials work (rl/learners/mbac/) calls these in order:
`confirm_linear` before the imagined trials, then `upright_model` (with `linear_upright`),
`start_linear` and `choose_policy` after them."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from segctl.rl.learners import BetweenTrials
    from segctl.rl.learners.mbac.mbac_options import MbacOptions


def upright_model(store: dict[str, Any], model: Any, rows: Any, targets: Any, observations: Any, opts: MbacOptions) -> Any:
    """`linear_upright`: mbac's model refitted on the transitions with |alpha| < linear_upright only (kept as
    their own least-squares statistics), trusted only there. Why: in the full fit the falls, most of
    the data, pull the linear part away from the upright, where a design must be right."""
    import numpy as np

    from segctl.rl.kernel.learned_model import accumulate, least_squares_weights
    from segctl.threads import single_blas_thread

    near = np.abs(observations[:-1, 0]) < opts.linear_upright
    accumulate(store["mbac_upright_gram"], store["mbac_upright_cross"], rows[near], targets[near])
    with single_blas_thread():
        weights = least_squares_weights(store["mbac_upright_gram"], store["mbac_upright_cross"], opts.ridge,
                                        len(opts.input_breaks))
    low, high = model.low.copy(), model.high.copy()
    low[0], high[0] = max(low[0], -opts.linear_upright), min(high[0], opts.linear_upright)
    return model._replace(weights=weights, low=low, high=high)


def confirm_linear(interval: BetweenTrials) -> dict[str, Any]:
    """`linear_start`, before the imagined trials: the real trial just run tests the last design taken. If it
    did not hold the link upright for a while (config.balance's window and threshold, anywhere in the
    trial), the actor goes back to what the design replaced and designs wait for a learning trial that
    holds it up again: the model rated the design, but the segway decides (a design in a model of few
    trials can exploit the model's errors: mbac-link-memory.toml's tuning seeds, 7 of 10 fallen at the
    end without this test). A test trial without exploration (`linear_test = "greedy"`) is judged as a
    greedy evaluation is, on what the sensors report: balanced over the trial's last window (a design
    that holds the link for a while and then lets it fall is not confirmed). With `linear_confirm_cost` c its
    cost must also be at most c times the cost of the trial that confirmed the last design: on the realistic
    plant a design has held the link while the wheel ran away at 13-18 rad/s, at 15 times the cost."""
    import numpy as np

    from segctl.rl.kernel.actor_critic import balanced
    from segctl.rl.learners.mbac import options
    from segctl.rl.learners.mbac.linear_start import held_upright

    learner, config = interval.learner, interval.config
    store, sample_time, band, opts = learner.arrays, learner.settings.sample_time, config.balance, options(config)
    held = held_upright(interval.trial.sensed, sample_time, band.window, band.threshold)
    greedy_test = opts.linear_test == "greedy"
    metrics: dict[str, Any] = {}
    if store["mbac_linear_pending"][0]:
        store["mbac_linear_pending"][0] = 0.0
        confirmed = balanced(interval.trial.sensed, sample_time, band.window, band.threshold) if greedy_test else held
        if confirmed and opts.linear_confirm_cost:
            cost, reference = -float(np.sum(interval.trial.rewards)), store["mbac_linear_confirmed_cost"]
            confirmed = reference[0] == 0.0 or cost <= opts.linear_confirm_cost * reference[0]
            if confirmed:
                reference[0] = cost
        metrics["linear_confirmed"] = confirmed
        if confirmed:
            store["mbac_linear_confirmed"][:] = store["mbac_linear_gains"]
        else:
            learner.actor[:] = store["mbac_linear_fallback"]
            store["mbac_linear_ready"][0] = 0.0
    if held or not opts.linear_after_hold:
        store["mbac_linear_ready"][0] = 1.0
    return metrics


def design_steps(opts: MbacOptions, sample_time: float, trial_steps: int) -> int:
    """The steps of the model a linear design is scored over: `linear_horizon`'s, or the trial's."""
    return max(1, int(round(opts.linear_horizon / sample_time))) if opts.linear_horizon > 0 else trial_steps


def design_plant(plant: Any, opts: MbacOptions) -> Any:
    """The plant record a design is searched on: the reward's, or with `linear_design_weights` as its Q."""
    import numpy as np

    if opts.linear_design_weights is None:
        return plant
    return plant._replace(state_weights=np.diag(np.asarray(opts.linear_design_weights, dtype=np.float64)))


def start_linear(interval: BetweenTrials, model: Any, start_state: Any, opts: MbacOptions) -> dict[str, Any]:
    """`linear_start`, after the imagined trials: once ready (`confirm_linear`), a linear feedback designed in
    the model replaces the learning actor where it does better there; the next real (learning) trial
    tests it, and the policy (greedy evaluations, policy.npz) takes it only once it has held there."""
    import numpy as np

    from segctl.rl.learners.mbac.linear_start import (
        LinearDesign,
        actor_model_cost,
        centre_values,
        design_cost,
        identified_lqr,
        kinematic_wheel_angle,
        linear_design,
        local_gains,
    )
    from segctl.rl.training import exploration_sequence

    learner, config = interval.learner, interval.config
    settings, store = learner.settings, learner.arrays
    if not store["mbac_linear_ready"][0]:
        return {"linear_taken": False}
    steps = design_steps(opts, settings.sample_time, settings.steps)
    plant = settings.plant()._replace(steps=steps)  # the reward's: what a design is judged on
    searched = design_plant(plant, opts)  # the design weights': what a design is searched on
    kept = store["mbac_linear_gains"]
    explorations = np.array([np.zeros(steps + 1)] + [
        exploration_sequence(config.learning, interval.trials_done, steps, interval.rng)
        for _ in range(opts.linear_noisy_trials)])
    actor_return = -actor_model_cost(learner, learner.actor, model, start_state, explorations, opts.model_delay)
    # linear_lqr: until a design has held, the identification recipe's LQR, whatever a model of a few falling
    # trials rates it (there every candidate may leave its trust box at once and score alike); with
    # linear_lqr_patience only for that many tests (all failed, since none confirmed), then the search
    patient = not opts.linear_lqr_patience or store["mbac_linear_lqr_tests"][0] < opts.linear_lqr_patience
    lqr = (identified_lqr(store["mbac_identified_gram"], store["mbac_identified_cross"], searched, opts.model_delay,
                          kinematic_wheel_angle(plant, opts.identified_wheel_angle == "kinematic"))
           if opts.linear_lqr and patient and not np.any(store["mbac_linear_confirmed"]) else None)

    def judged(gains: np.ndarray) -> LinearDesign:  # a design's return in the model, on the reward
        return LinearDesign(gains, -design_cost(gains, start_state, plant, model, explorations, opts.model_delay,
                                                learner.compensation, learner.wheel_integral))

    def search() -> LinearDesign:
        start_gains = local_gains(settings.grid, learner.actor, np.asarray(settings.grid.spacings))
        return judged(linear_design([start_gains, kept.copy()] if np.any(kept) else [start_gains], start_state,
                                    searched, model, opts.linear_restarts, explorations, interval.rng,
                                    opts.model_delay, learner.compensation, learner.wheel_integral).gains)

    design = judged(lqr) if lqr is not None else search()
    if lqr is not None and opts.linear_lqr_search:
        # and the search's, where the model rates it above the LQR: an identified model can be wrong in a way the
        # learned one already knows (a hold-out seed's LQR left the trust box at once, trial after trial)
        rival = search()
        if rival.model_return > design.model_return:
            design, lqr = rival, None
    taken = lqr is not None or design.model_return > actor_return
    if taken:
        if lqr is not None and opts.linear_lqr_patience:
            store["mbac_linear_lqr_tests"][0] += 1
        kept[:] = design.gains
        store["mbac_linear_fallback"][:] = learner.actor
        store["mbac_linear_pending"][0] = 1.0
        learner.actor[:] = centre_values(settings.grid, design.gains, plant.u_max, opts.linear_centres == "saturated")
    return {"linear_model_return": design.model_return, "actor_model_return": actor_return, "linear_taken": taken,
            **({"linear_lqr": lqr is not None} if opts.linear_lqr else {})}


def choose_policy(interval: BetweenTrials, model: Any, start_state: Any) -> dict[str, Any]:
    """`linear_start`'s policy (greedy evaluations, policy.npz): the learning actor as imagination left it
    (before a design awaiting its test replaced it; with `linear_policy = "untested"` the design itself), or
    the last design that held in a real trial, whichever the model rates higher (greedy, from the task's start);
    with `linear_policy = "held"` that design whenever there is one. Why "held": a model of noisy, delayed
    trials can rate an actor whose wheel runs away above a design the plant has kept up for trials on end."""
    import numpy as np

    from segctl.rl.learners.mbac import options
    from segctl.rl.learners.mbac.linear_start import actor_model_cost, centre_values

    learner, opts = interval.learner, options(interval.config)
    settings, store = learner.settings, learner.arrays
    pending = bool(store["mbac_linear_pending"][0])
    untested_policy = pending and opts.linear_policy == "untested"  # the design awaiting its test acts already
    actor = store["mbac_linear_fallback"] if pending and not untested_policy else learner.actor
    store["policy_actor"][:] = actor
    confirmed = store["mbac_linear_confirmed"]
    if not np.any(confirmed):
        return {"linear_policy": untested_policy}
    greedy = np.zeros((1, design_steps(opts, settings.sample_time, settings.steps) + 1))
    plant = settings.plant()
    design = centre_values(settings.grid, confirmed, plant.u_max, opts.linear_centres == "saturated")
    chosen = opts.linear_policy == "held" or actor_model_cost(
        learner, design, model, start_state, greedy, opts.model_delay) < actor_model_cost(
        learner, actor, model, start_state, greedy, opts.model_delay)
    if chosen:
        store["policy_actor"][:] = design
    return {"linear_policy": bool(chosen) or untested_policy}
