//! The acting loop of one actor process (Algorithm 1's left half): step E
//! environments, choose actions with the newest parameter snapshot (batched,
//! the recurrent state carried per env and reset at episode start), add
//! exploration noise (or, for a stochastic policy, sample from it), and publish every transition — tagged with the policy
//! version — to the replay. Snapshots are adopted between steps; stepping
//! never waits for the learner.
//!
//! The networks are behind the [`Policy`] trait so this crate does not
//! depend on libtorch; `deploy`'s `TorchPolicy` implements it over the
//! learner's acting networks. What the loop reports is a
//! [`proto::report::Report`] (the launcher parses the lines back).

use crate::env::{Env, EnvError, Info};
use proto::report::Report;
use proto::rng::Rng;
use proto::spec::EnvSpec;
use proto::transport::{ParamsError, ParamsSubscriber, TransitionSender, TransportError};
use proto::wire::{flags, TransitionHeader};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};

/// Batched inference over E envs with per-env recurrent state.
pub trait Policy {
    /// Floats of the flat parameter snapshot.
    fn param_len(&self) -> usize;
    /// Layout hash of the snapshot (see `proto::wire::layout_hash`).
    fn layout_hash(&self) -> u64;
    /// Loads a flat snapshot.
    fn load_flat(&mut self, params: &[f32]);
    /// Zeroes env `e`'s recurrent state (episode start).
    fn reset(&mut self, e: usize);
    /// Deterministic actions for all envs from `obs` [E, obs_dim] and the
    /// previous actions [E, act_dim]; writes [E, act_dim] into `out`,
    /// advancing every env's recurrent state.
    fn act(&mut self, obs: &[f32], prev_action: &[f32], out: &mut [f32]);
    /// The policy is a distribution that exploration samples from (SAC):
    /// the loop draws standard normal noise and calls
    /// [`Policy::act_sampled`] instead of adding Gaussian noise to `act`.
    fn samples(&self) -> bool {
        false
    }
    /// Sampled actions of a stochastic policy, with `std_normal` [E,
    /// act_dim] drawn by the caller, and their log-probabilities [E]; a
    /// policy that does not sample ignores the noise, acts
    /// deterministically and reports log-probability 0.
    fn act_sampled(&mut self, obs: &[f32], prev_action: &[f32], std_normal: &[f32], out: &mut [f32], log_prob: &mut [f32]) {
        let _ = std_normal;
        log_prob.fill(0.0);
        self.act(obs, prev_action, out)
    }
    /// Floats of one env's recurrent state ([`Policy::states`]); 0 for a
    /// policy without one.
    fn state_len(&self) -> usize {
        0
    }
    /// The recurrent state each env enters its next `act` on `obs [E,
    /// obs_dim]` with, `[E, state_len]` into `out` (for a recurrent net: the
    /// LSTM's h then c, and the last observation where the memory reads
    /// its change; zeros for an env whose episode starts there). The actor
    /// sends it with the transition when the learner trains from stored states.
    fn states(&self, obs: &[f32], out: &mut [f32]) {
        let _ = obs;
        out.fill(0.0);
    }
    /// The memory representation of env 0 after the last `act` (the LSTM
    /// output that summarises o_0..t and a_0..t-1), for the latent-state
    /// probe; None for a policy without a learned memory.
    fn memory(&self) -> Option<Vec<f32>> {
        None
    }
}

/// How the actor behaves.
#[derive(Debug, Clone)]
pub struct ActingOptions {
    pub actor: u32,
    pub seed: u64,
    /// Env steps of this actor with uniform random actions.
    pub start_steps: u64,
    /// Gaussian exploration noise std, as a fraction of the action half-range.
    pub expl_noise: f64,
    /// Stop after this many env steps of this actor (0 = until stopped).
    pub max_steps: u64,
    /// Run `eval_episodes` deterministic episodes every this many steps (0 = never).
    pub eval_every: u64,
    pub eval_episodes: usize,
    /// On-policy: episodes (all envs together) this actor finishes with
    /// one snapshot before it waits for a newer one — its share of a
    /// learner batch, so acting runs no further ahead of learning than
    /// synchronous PPO does (0 = never wait).
    pub episodes_per_snapshot: u64,
    /// Floats of acting state sent with each transition (0 = none; the
    /// plan's `state_dim`, which the policy's `state_len` must equal).
    pub state_dim: usize,
    /// Seed stream of this process: 0 for a run's first actor processes;
    /// another for a restarted or resumed one, so that its episodes and
    /// exploration noise are its own (evaluation keeps the run's seed).
    pub stream: u64,
    /// This actor's env steps in earlier processes of the run (a resumed
    /// run, a restarted actor): its evaluations keep the run's schedule,
    /// every `eval_every` steps from its first, instead of starting over.
    pub steps_before: u64,
}

/// Steps of a process until its first evaluation, when evaluations fall
/// every `every` steps of the actor and `before` of them were done by
/// earlier processes.
pub fn first_eval(every: u64, before: u64) -> u64 {
    if every == 0 {
        0
    } else {
        every - before % every
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ActingError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Params(#[from] ParamsError),
    #[error("learner.initial_state = \"stored\" sends {want} floats of acting state per transition, but the policy carries {policy}")]
    StateWidth { want: usize, policy: usize },
}

/// Per-env episode bookkeeping.
struct Slot {
    obs: Vec<f32>,
    prev_action: Vec<f32>,
    episode: u64,
    step: u64,
    ret: f64,
}

/// Seed of episode `episode` of env `e` of `actor`.
fn episode_seed(seed: u64, actor: u32, e: usize, episode: u64) -> u64 {
    let mut r = Rng::seed_stream(seed, ((actor as u64) << 40) ^ ((e as u64) << 20) ^ episode);
    r.next_u64()
}

/// Exploration: Gaussian noise scaled to the half-range, then clipped.
fn add_exploration_noise(spec: &EnvSpec, std: f64, rng: &mut Rng, a: &mut [f32]) {
    for (i, x) in a.iter_mut().enumerate() {
        let (lo, hi) = (spec.action_low[i] as f64, spec.action_high[i] as f64);
        let v = *x as f64 + rng.normal() * std * (hi - lo) / 2.0;
        *x = v.clamp(lo, hi) as f32;
    }
}

/// Exploring actions for all envs into `out`: a stochastic policy's
/// samples (standard normal noise drawn here; its mode unless `sample`)
/// with their log-probabilities in `log_prob`, or a deterministic policy's
/// actions plus Gaussian noise of std `expl_noise` half-ranges, clipped
/// (log-probability 0).
#[allow(clippy::too_many_arguments)]
fn explore(
    policy: &mut dyn Policy,
    spec: &EnvSpec,
    expl_noise: f64,
    sample: bool,
    rng: &mut Rng,
    obs: &[f32],
    prev_action: &[f32],
    noise: &mut [f32],
    out: &mut [f32],
    log_prob: &mut [f32],
) {
    if policy.samples() && sample {
        for n in noise.iter_mut() {
            *n = rng.normal() as f32;
        }
        policy.act_sampled(obs, prev_action, noise, out, log_prob);
    } else {
        log_prob.fill(0.0);
        policy.act(obs, prev_action, out);
        if !policy.samples() {
            for a in out.chunks_mut(spec.action_dim) {
                add_exploration_noise(spec, expl_noise, rng, a);
            }
        }
    }
}

fn uniform_action(spec: &EnvSpec, rng: &mut Rng, a: &mut [f32]) {
    for (i, x) in a.iter_mut().enumerate() {
        *x = rng.uniform(spec.action_low[i] as f64, spec.action_high[i] as f64) as f32;
    }
}

/// Sends the queued frame until delivered: a stalled replay (full,
/// restarting) keeps it queued here, so nothing is dropped. A hardware
/// actor's robots are safe-stopped at the first stall (their episodes end
/// at the next step), since no step can follow until the frame is out.
/// Returns false when stopped first.
fn send_queued_reliably(tx: &TransitionSender, stop: &AtomicBool, safety: Option<&Safety<'_>>) -> Result<bool, TransportError> {
    let mut stopped_robots = false;
    loop {
        match tx.send_queued() {
            Ok(()) => return Ok(true),
            Err(TransportError::Stalled { waited_ms, .. }) => {
                if let (Some(s), false) = (safety, stopped_robots) {
                    for h in s.handles {
                        h.safe_stop(&format!("the replay took no transition for {waited_ms} ms (down, restarting or full)"));
                    }
                    stopped_robots = true;
                }
                if stop.load(Ordering::Relaxed) {
                    return Ok(false);
                }
            }
            Err(e) => return Err(e),
        }
    }
}

/// Queues a transition into this step's frame; a full frame is sent first.
#[allow(clippy::too_many_arguments)]
fn queue_reliably(
    tx: &TransitionSender,
    h: TransitionHeader,
    obs: &[f32],
    act: &[f32],
    state: &[f32],
    stop: &AtomicBool,
    safety: Option<&Safety<'_>>,
) -> Result<bool, TransportError> {
    match tx.queue_with_state(h, obs, act, state) {
        Err(TransportError::PackFull { .. }) => {
            if !send_queued_reliably(tx, stop, safety)? {
                return Ok(false);
            }
            tx.queue_with_state(h, obs, act, state).map(|_| true)
        }
        r => r.map(|_| true),
    }
}

/// Adopts the newest snapshot into every policy, if any; returns its version.
fn adopt(params: &mut ParamsSubscriber, policies: &mut [&mut dyn Policy]) -> Result<Option<u64>, ParamsError> {
    let adopted = params.poll_with(|_, p| {
        for pol in policies.iter_mut() {
            pol.load_flat(p);
        }
    })?;
    Ok(adopted.map(|(h, ())| h.version))
}

/// Safety for hardware actors: when no fresh snapshot arrived for the
/// watchdog's timeout (or the learner is gone), every driver is told to stop
/// and the actor pauses until a snapshot arrives.
pub struct Safety<'a> {
    pub watchdog: &'a mut crate::exec::Watchdog,
    pub handles: &'a [crate::exec::ExecHandle],
}

/// Evaluation: its own env instance and its own policy copy (one slot), so
/// the training envs and their recurrent states are not disturbed.
pub struct Evaluator<'a> {
    pub env: &'a mut Box<dyn Env>,
    pub policy: &'a mut dyn Policy,
}

/// What [`run`] did: its env steps, and the episodes whose frames the
/// replay had not yet acknowledged ([`finish`] reports them once it has).
#[derive(Debug, Default)]
pub struct Acted {
    pub steps: u64,
    pub unreported: Vec<Report>,
}

/// Runs the acting loop until `stop` or `max_steps`; `report` receives
/// every [`Report`] — an episode's once the replay has acknowledged its
/// frames (made them durable), so that what actors report is what a crash
/// of any process keeps.
#[allow(clippy::too_many_arguments)]
pub fn run(
    opts: &ActingOptions,
    envs: &mut [Box<dyn Env>],
    mut eval: Option<Evaluator<'_>>,
    mut safety: Option<Safety<'_>>,
    policy: &mut dyn Policy,
    tx: &TransitionSender,
    params: &mut ParamsSubscriber,
    stop: &AtomicBool,
    mut report: impl FnMut(&Report),
) -> Result<Acted, ActingError> {
    let e_count = envs.len();
    let spec = envs[0].spec().clone();
    let (od, ad) = (spec.obs_dim(), spec.action_dim);
    // The seed of this process's episodes and noise.
    let seed = if opts.stream == 0 { opts.seed } else { Rng::seed_stream(opts.seed, opts.stream).next_u64() };
    let mut rng = Rng::seed_stream(seed, 0xac70 + opts.actor as u64);
    let mut slots = Vec::with_capacity(e_count);
    for (e, env) in envs.iter_mut().enumerate() {
        let r = env.reset(episode_seed(seed, opts.actor, e, 0))?;
        policy.reset(e);
        slots.push(Slot { obs: r.obs, prev_action: vec![0.0; ad], episode: 0, step: 0, ret: 0.0 });
    }
    let mut version = 0u64;
    let mut steps = 0u64;
    let mut next_eval = first_eval(opts.eval_every, opts.steps_before);
    let mut episodes_this_version = 0u64;
    let (mut obs_b, mut prev_b, mut act_b) = (vec![0.0; e_count * od], vec![0.0; e_count * ad], vec![0.0; e_count * ad]);
    let mut noise_b = vec![0.0f32; e_count * ad];
    let mut logp_b = vec![0.0f32; e_count];
    let sd = opts.state_dim;
    if sd > 0 && policy.state_len() != sd {
        return Err(ActingError::StateWidth { want: sd, policy: policy.state_len() });
    }
    let mut state_b = vec![0.0f32; e_count * sd];
    // Ended episodes, each with the frames the replay must acknowledge first.
    let mut unreported: VecDeque<(u64, Report)> = VecDeque::new();
    // Whether the last turn sent nothing (paused or waiting): the acks board
    // is then read here, as no send reads it.
    let mut idle = false;
    'acting: while !stop.load(Ordering::Relaxed) && (opts.max_steps == 0 || steps < opts.max_steps) {
        if idle && !unreported.is_empty() {
            tx.acknowledged()?;
        }
        report_acknowledged(tx, &mut unreported, &mut report);
        idle = true;
        let adopted = match eval.as_mut() {
            Some(ev) => adopt(params, &mut [&mut *policy, &mut *ev.policy])?,
            None => adopt(params, &mut [&mut *policy])?,
        };
        if let Some(v) = adopted {
            version = v;
            episodes_this_version = 0;
            report(&Report::Adopted { version, steps });
        }
        if let Some(s) = safety.as_mut() {
            if adopted.is_some() {
                s.watchdog.feed();
            }
            match s.watchdog.poll() {
                crate::exec::WatchState::Fresh => {}
                state => {
                    if state == crate::exec::WatchState::JustExpired {
                        for h in s.handles {
                            h.safe_stop("no fresh policy snapshot (learner slow or gone)");
                        }
                        report(&Report::Paused { steps });
                    }
                    params.wait(std::time::Duration::from_millis(100))?;
                    continue;
                }
            }
        }
        // After the watchdog: a robot waiting here is still safe-stopped
        // when the snapshots stop.
        if opts.episodes_per_snapshot > 0 && version > 0 && episodes_this_version >= opts.episodes_per_snapshot {
            // This snapshot's share is done: wait for the learner's next.
            params.wait(std::time::Duration::from_millis(100))?;
            continue;
        }
        if version == 0 && steps >= opts.start_steps {
            // Past the random phase an actor needs a policy: sleep until the
            // learner publishes one (no busy wait, stop still honoured).
            params.wait(std::time::Duration::from_millis(100))?;
            continue;
        }
        idle = false;
        for (e, s) in slots.iter().enumerate() {
            obs_b[e * od..(e + 1) * od].copy_from_slice(&s.obs);
            prev_b[e * ad..(e + 1) * ad].copy_from_slice(&s.prev_action);
        }
        if sd > 0 {
            // Before the policy steps: the state each env acts from now.
            policy.states(&obs_b, &mut state_b);
        }
        let random = version == 0 || steps < opts.start_steps;
        if !random {
            explore(policy, &spec, opts.expl_noise, true, &mut rng, &obs_b, &prev_b, &mut noise_b, &mut act_b, &mut logp_b);
        } else {
            logp_b.fill(0.0);
            if version > 0 {
                // Random phase: the policy still advances its memory.
                policy.act(&obs_b, &prev_b, &mut act_b);
            }
        }
        // Episodes that end on this step, reported once their frame is sent.
        let mut ended = Vec::new();
        for (e, env) in envs.iter_mut().enumerate() {
            let a = &mut act_b[e * ad..(e + 1) * ad];
            if random {
                uniform_action(&spec, &mut rng, a);
            }
            let st = env.step(a)?;
            let s = &mut slots[e];
            let state = &state_b[e * sd..(e + 1) * sd];
            // A cut step never happened (the driver timed out, failed or
            // was safe-stopped): no transition, and the episode ends at its
            // last real step, whose next observation is st.obs.
            if !st.cut {
                let mut f = if s.step == 0 { flags::FIRST } else { 0 };
                if st.terminated {
                    f |= flags::TERMINATED;
                }
                if st.truncated {
                    f |= flags::TRUNCATED;
                }
                let h = TransitionHeader { env: e as u32, episode: s.episode, step: s.step, policy_version: version, flags: f, reward: st.reward, log_prob: logp_b[e], ..Default::default() };
                if !queue_reliably(tx, h, &s.obs, a, state, stop, safety.as_ref())? {
                    break 'acting;
                }
                s.ret += st.reward as f64;
                s.step += 1;
                s.prev_action.copy_from_slice(a);
            }
            if st.done() {
                // o_T follows the last step so its target can bootstrap (a
                // cut first step leaves no episode to close).
                if s.step > 0 {
                    let h = TransitionHeader { env: e as u32, episode: s.episode, step: s.step, policy_version: version, flags: flags::FINAL_OBS, ..Default::default() };
                    if !queue_reliably(tx, h, &st.obs, a, state, stop, safety.as_ref())? {
                        break 'acting;
                    }
                    ended.push(Report::Episode { env: e, ret: s.ret, length: s.step, steps: steps + 1, version });
                    episodes_this_version += 1;
                }
                s.episode += 1;
                s.step = 0;
                s.ret = 0.0;
                s.prev_action.fill(0.0);
                s.obs = env.reset(episode_seed(seed, opts.actor, e, s.episode))?.obs;
                policy.reset(e);
            } else {
                s.obs = st.obs;
            }
        }
        // One frame per step for all envs (a sender sized for 2 E records).
        // Stopped while it waits, the frame stays queued for the flush:
        // its episodes and steps count once that has delivered it.
        let sent = send_queued_reliably(tx, stop, safety.as_ref())?;
        let frames = if sent { tx.sent() } else { tx.sent() + 1 };
        unreported.extend(ended.into_iter().map(|ev| (frames, ev)));
        steps += e_count as u64;
        if !sent {
            break 'acting;
        }
        tx.notify()?;
        if opts.eval_every > 0 && steps >= next_eval && version > 0 {
            next_eval += opts.eval_every;
            if let Some(Evaluator { env, policy }) = eval.as_mut() {
                let seed = opts.seed ^ 0xe7a1 ^ steps;
                if let Some(ev) = evaluate_unless_stopped(env, &mut **policy, opts.eval_episodes, seed, stop)? {
                    report(&Report::Eval { steps, version, mean: ev.mean, std: ev.std, success: ev.success, episodes: ev.returns.len() });
                }
            }
        }
    }
    report_acknowledged(tx, &mut unreported, &mut report);
    Ok(Acted { steps, unreported: unreported.into_iter().map(|(_, r)| r).collect() })
}

/// Reports the episodes whose frames the replay has acknowledged (as of the
/// sender's last look at the board).
fn report_acknowledged(tx: &TransitionSender, unreported: &mut VecDeque<(u64, Report)>, report: &mut impl FnMut(&Report)) {
    while unreported.front().is_some_and(|(frames, _)| tx.acked() >= *frames) {
        report(&unreported.pop_front().expect("checked").1);
    }
}

/// After [`run`]: waits until the replay has acknowledged every frame
/// ([`flush`]), then reports what `acted` left unreported.
pub fn finish(tx: &TransitionSender, stop: &AtomicBool, acted: Acted, say: impl FnMut(&str), mut report: impl FnMut(&Report)) -> Result<u64, TransportError> {
    flush(tx, stop, say)?;
    for r in &acted.unreported {
        report(r);
    }
    Ok(acted.steps)
}

/// Results of deterministic evaluation episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalResult {
    pub returns: Vec<f64>,
    pub mean: f64,
    pub std: f64,
    /// Fraction of episodes whose info scalar `success` was > 0 at the end
    /// (0 when the task reports none).
    pub success: f64,
    /// Steps of each episode.
    pub lengths: Vec<u64>,
    /// Episodes the time limit ended (truncated, not terminated): a policy
    /// that neither reaches nor fails the task's end state.
    pub time_limit: usize,
}

/// Runs `episodes` deterministic episodes on `env` with a one-slot policy
/// (episode seeds `seed`, `seed + 1`, ...).
pub fn evaluate(env: &mut Box<dyn Env>, policy: &mut dyn Policy, episodes: usize, seed: u64) -> Result<EvalResult, EnvError> {
    let never = AtomicBool::new(false);
    Ok(evaluate_unless_stopped(env, policy, episodes, seed, &never)?.expect("never stopped"))
}

/// [`evaluate`], abandoned (`None`) at the first step after `stop` is set:
/// an actor asked to stop flushes its frames at once rather than after its
/// evaluation's remaining episodes (a pixel task's take tens of seconds).
pub fn evaluate_unless_stopped(env: &mut Box<dyn Env>, policy: &mut dyn Policy, episodes: usize, seed: u64, stop: &AtomicBool) -> Result<Option<EvalResult>, EnvError> {
    let spec = env.spec().clone();
    let ad = spec.action_dim;
    let mut returns = Vec::with_capacity(episodes);
    let mut lengths = Vec::with_capacity(episodes);
    let (mut successes, mut time_limit) = (0, 0);
    for k in 0..episodes {
        let mut obs = env.reset(seed.wrapping_add(k as u64))?.obs;
        policy.reset(0);
        let mut prev = vec![0.0; ad];
        let mut a = vec![0.0; ad];
        let (mut ret, mut len) = (0.0, 0u64);
        loop {
            if stop.load(Ordering::Relaxed) {
                policy.reset(0);
                return Ok(None);
            }
            policy.act(&obs, &prev, &mut a);
            let st = env.step(&a)?;
            ret += st.reward as f64;
            // A cut step did not happen (a driver fault, a diverged simulation).
            len += u64::from(!st.cut);
            prev.copy_from_slice(&a);
            if st.done() {
                if st.info.scalar(&spec, "success").unwrap_or(0.0) > 0.0 {
                    successes += 1;
                }
                if st.truncated && !st.terminated && !st.cut {
                    time_limit += 1;
                }
                break;
            }
            obs = st.obs;
        }
        returns.push(ret);
        lengths.push(len);
    }
    policy.reset(0);
    let n = returns.len().max(1) as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    Ok(Some(EvalResult { returns, mean, std, success: successes as f64 / n, lengths, time_limit }))
}

/// What [`visit_rollouts`] shows of one step: the observation o_t, the
/// policy's memory right after it read o_t, the info that came with o_t
/// (its privileged state), the action taken (noise included) and what the
/// step returned; `episode` and `t` say which step it was.
pub struct Visit<'a> {
    pub obs: &'a [f32],
    pub memory: Option<Vec<f32>>,
    pub info: &'a Info,
    pub action: &'a [f32],
    pub outcome: &'a crate::env::Step,
    pub episode: u64,
    pub t: u64,
}

/// Runs a one-slot policy with Gaussian exploration noise `expl_noise` (a
/// stochastic policy: sampled from, when `expl_noise > 0`) for
/// `steps` env steps, in episodes seeded `seed`, `seed + 1`, ...; calls
/// `visit` once per step, after it. Returns the episodes begun.
pub fn visit_rollouts(
    env: &mut Box<dyn Env>,
    policy: &mut dyn Policy,
    steps: u64,
    seed: u64,
    expl_noise: f64,
    mut visit: impl FnMut(Visit<'_>),
) -> Result<u64, EnvError> {
    let spec = env.spec().clone();
    let mut rng = Rng::seed_stream(seed, 0x7072_6f62);
    let (mut done_steps, mut episodes) = (0, 0);
    let mut a = vec![0.0; spec.action_dim];
    let mut noise = vec![0.0; spec.action_dim];
    while done_steps < steps {
        let r = env.reset(seed.wrapping_add(episodes))?;
        episodes += 1;
        policy.reset(0);
        let (mut obs, mut info) = (r.obs, r.info);
        let mut prev = vec![0.0; spec.action_dim];
        let mut t = 0;
        while done_steps < steps {
            explore(policy, &spec, expl_noise, expl_noise > 0.0, &mut rng, &obs, &prev, &mut noise, &mut a, &mut [0.0]);
            let memory = policy.memory();
            let st = env.step(&a)?;
            visit(Visit { obs: &obs, memory, info: &info, action: &a, outcome: &st, episode: episodes - 1, t });
            done_steps += 1;
            t += 1;
            prev.copy_from_slice(&a);
            if st.done() {
                break;
            }
            (obs, info) = (st.obs, st.info);
        }
    }
    policy.reset(0);
    Ok(episodes)
}

/// After the loop: waits until the replay has acknowledged every frame
/// sent. The replay may be pacing inserts (rate limiter) or restarting, so
/// this waits as long as it makes progress or a new replay instance appears
/// (each within `FLUSH_PATIENCE`, a sixth of it once stopped); `say` hears
/// the waits.
pub fn flush(tx: &TransitionSender, stop: &AtomicBool, mut say: impl FnMut(&str)) -> Result<(), TransportError> {
    let mut acked = tx.acknowledged()?;
    let mut instance = tx.replay_instance();
    let mut since = std::time::Instant::now();
    loop {
        match tx.flush(std::time::Duration::from_secs(2)) {
            Ok(()) => return Ok(()),
            Err(TransportError::Unacknowledged { acked: now, sent, .. }) => {
                // Stopped (Ctrl-C, a dying launcher): less patience.
                let patience = if stop.load(Ordering::Relaxed) { FLUSH_PATIENCE / 6 } else { FLUSH_PATIENCE };
                if now != acked || tx.replay_instance() != instance {
                    say(&format!("replay has acknowledged {now} of {sent} frames, waiting"));
                    (acked, instance, since) = (now, tx.replay_instance(), std::time::Instant::now());
                } else if since.elapsed() >= patience {
                    return Err(TransportError::Unacknowledged { sent, acked: now, queued: tx.queued() });
                }
            }
            Err(e) => return Err(e),
        }
    }
}

/// How long [`flush`] waits without progress: longer than a replay's
/// restart (backoff, checkpoint load, log recovery).
pub const FLUSH_PATIENCE: std::time::Duration = std::time::Duration::from_secs(60);
