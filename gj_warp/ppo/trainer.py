"""Batched PPO for every configuration of SPEC §8, in one ``train()`` that reads in the order of the algorithm.

Per iteration: (1) roll out T steps of all N envs with the policy (actions sampled on the device, episode
statistics accumulated on the device: no host round trip inside the rollout; on CUDA each step one captured
graph, TrainConfig.rollout_graph), (2) GAE, (3) fold the
rollout into the observation normaliser, (4) ``update_epochs`` passes of minibatch PPO updates (sequences
of seq_len steps from their stored initial LSTM states when recurrent), (5) one host read of the metrics
and the NaN guard's flags, (6) checkpoint and log. Names follow CleanRL's ppo_continuous_action.
"""

from __future__ import annotations

import contextlib
import json
import random
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch

from gj_warp.atomic import remove_stale_temporaries
from gj_warp.errors import ConfigError
from gj_warp.ppo.best import BEST_NAME, BestTracker, greedy_scorer
from gj_warp.ppo.checkpoint import (
    CHECKPOINT_NAME, config_payload, env_state_dict, load_checkpoint, load_env_state, load_weights, restore_rng,
    rng_state, save_checkpoint, snapshot,
)
from gj_warp.ppo.config import TrainConfig, config_to_dict
from gj_warp.ppo.cuda_graph import CapturedCall
from gj_warp.ppo.episode_stats import add_finished_episodes
from gj_warp.ppo.gae import compute_gae
from gj_warp.ppo.interrupts import DeferredInterrupt
from gj_warp.ppo.loss import LOSS_METRICS, ppo_loss
from gj_warp.ppo.nan_guard import NanGuard
from gj_warp.ppo.networks import Agent, reset_into
from gj_warp.ppo.normalizer import IdentityNormalizer, RunningNormalizer
from gj_warp.ppo.observations import make_observation_transform
from gj_warp.ppo.outcome import TrainResult, interrupted
from gj_warp.ppo.run_dir import RUN_FILES, check_resume_config, claim_run_dir, owns_run_dir
from gj_warp.ppo.run_log import (
    CURVE_NAME, CurveWriter, MetricsLog, iteration_row, open_episode_recorder, progress_bar, read_host, window_summary,
)
from gj_warp.ppo.storage import RolloutCarry, RolloutStorage
from gj_warp.ppo.sync import LocalSync
from gj_warp.ppo.truncation import TruncationPlan
from gj_warp.results import atomic_write_text
from gj_warp.seeding import fold_seed

@owns_run_dir  # one writer per run folder
def train(cfg: TrainConfig, env=None, sync: LocalSync | None = None, best_env=None) -> TrainResult:
    """Train a policy as configured; ``env`` defaults to GroupJoinEnv(cfg.env) on cfg.device. ``best_env`` is
    where best.pt is chosen (gj_warp/ppo/best.py): by default a GroupJoinEnv of cfg.env with best_episodes
    envs when the trainer made ``env`` itself; a run on a given env keeps no best.pt unless one is given."""
    if cfg.distributed and sync is None:
        raise ConfigError("TrainConfig.distributed = True trains under torchrun through "
                          "gj_warp.ppo.distributed.train_distributed (as scripts/train.py --distributed does)")
    sync = sync or LocalSync()
    run_dir = Path(cfg.resume or cfg.run_dir)
    claim_run_dir(cfg, run_dir, sync.is_main)
    device = sync.torch_device(cfg.device)
    ppo = cfg.ppo
    own_envs = []
    if env is None:
        from gj_warp.env import GroupJoinEnv

        env = GroupJoinEnv(cfg.env, device=device)
        if cfg.best_every and best_env is None and sync.is_main:
            best_env = GroupJoinEnv(cfg.env.replace(num_envs=cfg.best_episodes, spawn="random"), device=device)
            own_envs.append(best_env)
    if env.num_envs != cfg.env.num_envs:
        raise ConfigError(f"the env has {env.num_envs} envs but EnvConfig.num_envs = {cfg.env.num_envs}")
    num_envs, num_steps = env.num_envs, ppo.num_steps
    # with W data-parallel ranks an iteration is one PPO iteration on W·N envs; total_steps counts them all
    batch_size = cfg.batch_size * sync.world_size
    num_iterations = cfg.total_steps // batch_size

    # ---- setup: networks, optimiser, normaliser, storage, one generator for action noise and minibatches
    if device.type == "cpu" and cfg.cpu_threads:
        torch.set_num_threads(cfg.cpu_threads)
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = cfg.tf32  # process-wide: one training run per process
    random.seed(cfg.seed)
    np.random.seed(fold_seed(cfg.seed, 32))  # the seed itself below 2**32 (gj_warp/seeding.py)
    torch.manual_seed(fold_seed(cfg.seed, 64))
    # data-parallel ranks share the initial weights (torch.manual_seed above) but not their episodes or noise;
    # the offset keeps rank r of seed s clear of rank 0 of the nearby seeds a study uses
    rank_seed = sync.rank_seed(cfg.seed)
    transform = make_observation_transform(env, cfg.net)
    action_dim = int(env.single_action_space.shape[0])
    agent = Agent(transform.input_dim, action_dim, cfg.net, speed_dim=transform.speed_dim).to(device)
    # fused: one kernel for all parameters (on this CPU 4-8x faster than the per-tensor loop for small nets)
    optimizer = torch.optim.Adam(agent.parameters(), lr=ppo.learning_rate, eps=ppo.adam_eps, fused=True)
    normalizer_cls = RunningNormalizer if ppo.normalize_obs else IdentityNormalizer
    normalizer = normalizer_cls(transform.input_dim, device, clip=ppo.obs_clip)
    storage = RolloutStorage(num_steps, num_envs, transform.input_dim, action_dim, device,
                             cfg.net.lstm_size, ppo.seq_len, keep_raw=ppo.normalize_obs)
    generator = torch.Generator(device=device)
    generator.manual_seed(fold_seed(rank_seed, 64))
    named_params = list(agent.named_parameters())
    params = [p for _, p in named_params]
    guard = NanGuard(named_params, ppo.num_minibatches, device)
    truncation = TruncationPlan(env, num_steps, device)

    # step 4's minibatch: it reads and writes only these tensors, in place, so that it can run as one captured
    # CUDA graph (TrainConfig.captures_update); the same function runs eagerly otherwise
    data: dict[str, torch.Tensor] = {}  # the rollout as minibatches index it (views of storage when feed-forward)
    units = cfg.num_sequences if agent.recurrent else cfg.batch_size
    minibatch_size = units // ppo.num_minibatches
    index = torch.zeros(minibatch_size, dtype=torch.long, device=device)  # the minibatch's samples (or sequences)
    coefs = torch.zeros(2, device=device)  # this iteration's clip ε and entropy β
    metric_sums = torch.zeros(len(LOSS_METRICS), device=device)

    def minibatch_gradients() -> None:
        """The PPO loss of samples ``index`` of ``data``, its gradients (summed over ranks), their norms for the
        guard and the clip to max_grad_norm; the loss metrics are added to metric_sums."""
        if agent.recurrent:
            mb = {k: v[:, index] for k, v in data.items() if k != "initial_hidden"}
            h0 = data["initial_hidden"][:, index]
            mean = agent.policy.sequence(mb["inputs"], mb["episode_starts"], (h0[0], h0[1]))
            new_value = agent.value.sequence(mb["inputs"], mb["episode_starts"], (h0[2], h0[3])).squeeze(-1)
        else:
            mb = {k: v[index] for k, v in data.items()}
            mean = agent.policy.step(mb["inputs"], None)[0]
            new_value = agent.value.step(mb["inputs"], None)[0].squeeze(-1)
        new_logprob = agent.log_prob(mean, mb["actions"])
        # normalised with the statistics of the minibatch over all ranks
        advantages = sync.normalize_advantages(mb["advantages"]) if ppo.norm_adv else mb["advantages"]
        loss, metrics = ppo_loss(new_logprob, mb["logprobs"], advantages, new_value, mb["values"], mb["returns"],
                                 agent.entropy(), coefs[0], coefs[1], ppo.vf_coef, ppo.clip_vloss, norm_adv=False)
        optimizer.zero_grad(set_to_none=False)
        loss.backward()
        sync.gradients(params)
        grads = [p.grad for p in params]
        # what clip_grad_norm_ computes, kept per parameter so the guard can name a bad one
        grad_norms = torch.stack(torch._foreach_norm(grads))
        grad_norm = torch.linalg.vector_norm(grad_norms)
        guard.watch_minibatch(torch.stack([metrics["pg_loss"], metrics["v_loss"], metrics["entropy"]]), grad_norms)
        if ppo.max_grad_norm > 0:
            torch._foreach_mul_(grads, torch.clamp(ppo.max_grad_norm / (grad_norm + 1e-6), max=1.0))
        metric_sums.add_(torch.stack([metrics[k] for k in LOSS_METRICS[:-1]] + [grad_norm]))

    gradients = CapturedCall(minibatch_gradients, capture=cfg.captures_update, device=device)

    # step 1's env step, likewise: it writes the storage rows at the device counter step_index, the carry and the
    # buffers below in place, so that it can run as one captured CUDA graph (TrainConfig.captures_rollout, with an env
    # that steps on the device alone: GroupJoinEnv.step_on_device); the same function runs eagerly otherwise
    capture_rollout = cfg.captures_rollout and hasattr(env, "step_on_device")
    step_index = torch.zeros(1, dtype=torch.long, device=device)
    env_actions = torch.zeros(num_envs, action_dim, device=device)
    done = torch.zeros(num_envs, device=device)
    episode_totals = None  # [count, return, success, length, *reward terms] of the episodes ended in this rollout
    stepped: dict = {}  # the env's step outputs (its own buffers when captured) and the value LSTM state before reset

    def rollout_step(step: int) -> None:
        """Step ``step`` of every env: the policy acts on the carry's network input, the env steps, the rollout keeps
        what PPO needs, and the carry takes the next network input (a replay ignores ``step``: RolloutStorage.write)."""
        nonlocal episode_totals
        at = step_index if capture_rollout else step
        # on CUDA the env launches on the current stream: a warm-up's side stream, or the capture's
        stream = torch.cuda.current_stream(device) if capture_rollout and device.type == "cuda" else None
        with env.launching_on(stream) if capture_rollout else contextlib.nullcontext():
            inputs = normalizer(carry.raw)
            storage.write(at, inputs=inputs, raw_inputs=carry.raw, episode_starts=carry.episode_start)
            mean, policy_hidden = agent.policy.step(inputs, carry.policy_hidden)
            value, value_hidden = agent.value.step(inputs, carry.value_hidden)
            value = value.squeeze(-1)
            actions = agent.sample(mean, generator)
            storage.write(at, actions=actions, logprobs=agent.log_prob(mean, actions), values=value)
            # NaN actions become 0 so the env is not the one to fail; the guard reports the cause below
            torch.clamp(torch.nan_to_num(actions), -1.0, 1.0, out=env_actions)
            obs, reward, terminated, truncated, info = (env.step_on_device if capture_rollout else env.step)(env_actions)
            done.copy_(terminated | truncated)
            storage.write(at, rewards=reward, dones=done)
            if ppo.truncation_bootstrap == "final_obs":
                truncation.watch(at, truncated)  # the bootstrap itself follows the step, eagerly
            elif ppo.truncation_bootstrap == "current_value":
                storage.write(at, truncation_values=torch.where(truncated, value, torch.zeros_like(value)))
            episode_totals = add_finished_episodes(episode_totals, carry, done, info)  # in place from the second step on
            carry.raw.copy_(transform(obs, carry.feature_history, done))
            reset_into(carry.policy_hidden, policy_hidden, done)
            reset_into(carry.value_hidden, value_hidden, done)
            carry.episode_start.copy_(done)
            if capture_rollout:
                step_index.add_(1)
        stepped.update(reward=reward, terminated=terminated, truncated=truncated, info=info, value_hidden=value_hidden)

    rollout = CapturedCall(rollout_step, capture=capture_rollout, device=device, generators=(generator,))

    if cfg.resume:
        saved = load_checkpoint(run_dir, map_location=device)
        check_resume_config(cfg, saved["config"])
        load_weights(agent, saved["agent"], run_dir / CHECKPOINT_NAME)  # one line when they do not fit, or are NaN
        optimizer.load_state_dict(saved["optimizer"])
        normalizer.load_state_dict(saved["normalizer"])
        own = sync.own_state(saved)  # this rank's generators, envs and carry
        restore_rng(own["rng"], generator)
        load_env_state(env, own["env"])
        carry = RolloutCarry(**own["carry"])
        start_iteration, global_step, wall_before = saved["iteration"], saved["global_step"], saved["wall_s"]
    else:
        obs, _ = env.reset(seed=rank_seed)
        history = transform.initial_history(num_envs, device)
        carry = RolloutCarry(raw=transform(obs, history, torch.ones(num_envs, device=device)),
                             episode_start=torch.ones(num_envs, device=device),
                             policy_hidden=agent.policy.initial_state(num_envs, device),
                             value_hidden=agent.value.initial_state(num_envs, device), feature_history=history)
        start_iteration, global_step, wall_before = 0, 0, 0.0
    sync.broadcast_parameters(params)
    if sync.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        # temporaries of a process killed mid-write (this rank is the directory's only writer)
        remove_stale_temporaries(run_dir, (*RUN_FILES, CURVE_NAME, "config.json"))
        atomic_write_text(run_dir / "config.json", json.dumps(config_to_dict(cfg), indent=2) + "\n")
        log = MetricsLog(run_dir, keep_until_iteration=start_iteration, tensorboard=cfg.tensorboard)
        curve = CurveWriter(run_dir / CURVE_NAME, title=cfg.preset)
    recorder = open_episode_recorder(cfg, env, run_dir, start_iteration) if cfg.log_episodes and sync.is_main else None
    log_ids = torch.arange(cfg.log_episodes, device=device)
    log_endings = torch.zeros(cfg.log_episodes, device=device)  # episode endings seen by the logging window
    logging_now = False
    window: deque = deque(maxlen=max(1, 20))  # recent iterations' (episodes, successes, return sum) for display
    best = BestTracker() if cfg.best_every and best_env is not None and sync.is_main else None
    if best is not None:
        score_greedily = greedy_scorer(best_env, cfg.net, cfg.best_seed)
        if cfg.resume and "best" in saved:
            best.load_state_dict(saved["best"])
    progress = progress_bar(cfg.preset, num_iterations * batch_size, global_step) if cfg.progress and sync.is_main else None

    def rank_state() -> dict:
        """What is this rank's own: its random generators, its envs and its rollout carry."""
        return {"rng": rng_state(generator), "env": env_state_dict(env),
                "carry": {k: getattr(carry, k) for k in RolloutCarry.__dataclass_fields__}}

    def payload(iteration: int, wall_s: float, rank_states: dict) -> dict:
        return {
            "config": config_payload(cfg), "iteration": iteration, "global_step": global_step, "wall_s": wall_s,
            "agent": agent.state_dict(), "optimizer": optimizer.state_dict(), "normalizer": normalizer.state_dict(),
            **rank_state(), "transform": transform.description, **rank_states,
            **({"best": best.state_dict()} if best is not None else {}),
        }

    def save(iteration: int, wall_s: float, rank_states: dict, name: str = CHECKPOINT_NAME) -> None:
        save_checkpoint(run_dir / name, payload(iteration, wall_s, rank_states))

    # Ctrl-C drops the partial iteration and writes the last completed one: one process keeps a copy of the
    # checkpoint it would write after each iteration that wrote none (a copy, since the next rollout changes
    # the tensors in place). Data-parallel ranks cannot gather at an interrupt: they resume from the last
    # periodic checkpoint.
    single_process = sync.world_size == 1
    saved_iteration = start_iteration if cfg.resume else None
    unsaved = snapshot(payload(0, 0.0, {})) if single_process and not cfg.resume else None
    held_interrupt = DeferredInterrupt()

    process_start = time.monotonic()
    iteration, finished, row = start_iteration, start_iteration >= num_iterations, {}
    try:
        while iteration < num_iterations:
            iteration += 1
            iteration_start, iteration_cpu = time.perf_counter(), time.process_time()
            learning_rate, clip_coef, ent_coef = ppo.schedule(iteration, num_iterations)
            for group in optimizer.param_groups:
                group["lr"] = learning_rate

            # a logging window opens every log_every iterations and stays open until every logged env has
            # finished an episode that began inside it (so the log holds whole episodes)
            if recorder is not None and not logging_now and (iteration - 1) % cfg.log_every == 0:
                recorder.start()
                log_endings.zero_()
                logging_now = True

            # ---- 1. rollout: T steps of every env; statistics of finished episodes summed on the device
            if ppo.truncation_bootstrap == "final_obs":
                truncation.plan()
            with torch.no_grad():
                step_index.zero_()
                if episode_totals is not None:
                    episode_totals.zero_()
                if ppo.truncation_bootstrap == "final_obs" and truncation.enabled:
                    storage.truncation_values.zero_()  # the plan writes only the envs it lists
                for step in range(num_steps):
                    storage.store_initial_hidden(step, carry.policy_hidden, carry.value_hidden)
                    rollout(step)  # rollout_step above, or its CUDA graph
                    truncated, info = stepped["truncated"], stepped["info"]
                    # a truncated episode did not end: its target is r + γ·V(final_obs), with the state before reset
                    if ppo.truncation_bootstrap == "final_obs":
                        truncation.bootstrap(
                            storage.truncation_values[step], step, truncated, info["final_obs"], stepped["value_hidden"],
                            lambda obs, hidden: agent.value.step(normalizer(transform(obs)), hidden)[0].squeeze(-1))
                    if logging_now:
                        recorder.record_step(env_actions, stepped["reward"], stepped["terminated"], truncated, info)
                        log_endings += done[log_ids]
                next_value = agent.value.step(normalizer(carry.raw), carry.value_hidden)[0].squeeze(-1)
            episode_stats = episode_totals
            global_step += batch_size

            if device.type == "cuda":
                torch.cuda.synchronize(device)  # once per iteration, to split the time into rollout and update
            rollout_s = time.perf_counter() - iteration_start

            # ---- 2. advantages and returns (GAE with truncation bootstrapping)
            advantages, returns = compute_gae(storage.rewards, storage.values, storage.dones, storage.truncation_values,
                                              next_value, ppo.gamma, ppo.gae_lambda)
            storage.advantages.copy_(advantages)
            storage.returns.copy_(returns)

            # ---- 3. the observation normaliser folds in this rollout (frozen during it, so training sees what acting saw)
            if storage.raw_inputs is not None:
                normalizer.merge(*sync.moments(*normalizer.moments(storage.raw_inputs.reshape(-1, transform.input_dim))))

            # ---- 4. PPO update: update_epochs passes over the rollout in num_minibatches minibatches
            guard.begin_iteration()
            storage.fill(data, agent.recurrent, in_place=cfg.captures_update)
            coefs[0].fill_(clip_coef)
            coefs[1].fill_(ent_coef)
            metric_sums.zero_()
            for epoch in range(ppo.update_epochs):
                order = torch.randperm(units, generator=generator, device=device)
                for minibatch in range(ppo.num_minibatches):
                    index.copy_(order[minibatch * minibatch_size:(minibatch + 1) * minibatch_size])
                    gradients()  # minibatch_gradients above, or its CUDA graph
                    optimizer.step()

            # ---- 5. one host read: episode statistics, loss metrics, NaN guard flags
            flat_values, flat_returns = storage.values.reshape(-1), storage.returns.reshape(-1)
            explained_variance = 1.0 - (flat_returns - flat_values).var() / flat_returns.var().clamp(min=1e-12)
            observations = storage.raw_inputs if storage.raw_inputs is not None else storage.inputs
            episode_stats = sync.statistics(episode_stats)
            log_window = log_endings.min().reshape(1) if cfg.log_episodes else torch.zeros(1, device=device)
            loss_means = sync.average(metric_sums / (ppo.update_epochs * ppo.num_minibatches))  # over ranks too
            host = read_host({
                "episodes": episode_stats, "losses": loss_means,
                "explained_variance": explained_variance, "log_std_mean": agent.log_std.detach().mean(),
                "log_window": log_window, "guard": guard.flags(observations, storage.rewards),
                "truncation_missed": truncation.missed.reshape(1),
            })
            guard.check(host["guard"], iteration, observations, storage.rewards)
            truncation.check(host["truncation_missed"][0], iteration)
            if logging_now and host["log_window"][0] >= 2:  # the first ending closes the episode the window opened in
                logging_now = False

            # ---- 6. bookkeeping: metrics row, progress, checkpoint
            wall_s = wall_before + time.monotonic() - process_start
            row = iteration_row(host, carry.term_names, iteration=iteration, global_step=global_step,
                                wall_s=wall_s, batch_size=batch_size, elapsed_s=time.perf_counter() - iteration_start,
                                rollout_s=rollout_s, cpu_s=time.process_time() - iteration_cpu,
                                learning_rate=learning_rate, clip_coef=clip_coef, ent_coef=ent_coef)
            episodes, return_sum, success_sum = host["episodes"][:3]
            window.append((episodes, success_sum, return_sum))
            finished = iteration >= num_iterations
            greedy = None
            if best is not None and (iteration % cfg.best_every == 0 or finished):  # not at other stops: exact resume
                greedy = score_greedily(agent, normalizer)
                row["greedy_success_rate"], row["greedy_return_mean"] = greedy
            stop = finished or (cfg.stop_after_iterations and iteration >= cfg.stop_after_iterations) or (
                cfg.time_limit_s and time.monotonic() - process_start >= cfg.time_limit_s)
            stop = sync.any_rank(bool(stop))  # ranks stop together (each reads the time limit on its own clock)
            checkpoint_now = iteration % cfg.checkpoint_every == 0 or stop
            rank_states = sync.gather_rank_states(rank_state) if checkpoint_now else {}
            with held_interrupt.section():  # the metrics row and the state to resume from stay one iteration
                if sync.is_main:
                    log.append(row)
                    if greedy is not None and best.update(iteration, global_step, *greedy):
                        save(iteration, wall_s, {}, BEST_NAME)  # for evaluation: the main rank's own state only
                    if checkpoint_now:
                        save(iteration, wall_s, rank_states)
                        saved_iteration, unsaved = iteration, None
                        curve.update(log.rows, final=stop)
                    elif single_process:
                        unsaved = snapshot(payload(iteration, wall_s, {}))
                    if progress is not None:
                        recent = window_summary(window)
                        progress.update(batch_size)
                        progress.set_postfix(sps=f"{row['sps']:.0f}", success=f"{recent['success_rate']:.2f}",
                                             ret=f"{recent['return_mean']:.3f}", refresh=False)
            if stop:
                break
    except KeyboardInterrupt:
        held_interrupt.ignore_further()  # a second Ctrl-C must not cut the stop short (restored below)
        if unsaved is not None:
            save_checkpoint(run_dir / CHECKPOINT_NAME, unsaved)
            saved_iteration = unsaved["iteration"]
        raise interrupted(run_dir, saved_iteration, single_process) from None
    finally:
        if progress is not None:
            progress.close()
        if sync.is_main:
            log.close()
        if recorder is not None:
            recorder.close()  # episodes in progress are written as unfinished
        for own in own_envs:
            own.close()
        held_interrupt.restore()
    if recorder is not None:
        row["episode_log"] = recorder.counts
    wall_s = wall_before + time.monotonic() - process_start
    return TrainResult(run_dir, iteration, global_step, finished, wall_s, row, window_summary(window), start_iteration)
