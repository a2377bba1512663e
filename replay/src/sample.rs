//! Sampling for Algorithm 2: N windows of T = burn-in + L1 + L2 consecutive
//! steps, each starting uniformly at random among the stored training steps,
//! written straight into a flat batch payload ([`proto::wire::BatchLayout`]).

use crate::store::SequenceStore;
use proto::rng::Rng;
use proto::wire::{flags, BatchLayout};

const NONE: u32 = u32::MAX;

/// Where windows may start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Starts {
    /// At any stored training step (uniformly).
    #[default]
    Anywhere,
    /// Only at an episode's first step (`learner.initial_state =
    /// "episode"`): each stored episode whose first step is still stored,
    /// uniformly (so, unlike [`Starts::Anywhere`], the steps of short
    /// episodes are drawn more often than those of long ones).
    EpisodeFirst,
}

impl Starts {
    /// The starts a run's plan asks for.
    pub fn of(plan: &proto::plan::Plan) -> Starts {
        if plan.config.learner.initial_state == proto::config::InitialState::Episode {
            Starts::EpisodeFirst
        } else {
            Starts::Anywhere
        }
    }
}

/// Picks a start slot uniformly among valid starts (rejection sampling over
/// the stored slots; final-observation frames are rejected, and with
/// [`Starts::EpisodeFirst`] every step but an episode's first). `None` when
/// the store holds no such step.
pub fn sample_start(store: &SequenceStore, rng: &mut Rng, starts: Starts) -> Option<usize> {
    let len = store.len();
    if len == 0 || (starts == Starts::EpisodeFirst && store.first_steps() == 0) {
        return None;
    }
    // Non-starts are final-observation frames (at most half of the slots)
    // and each live stream's newest step (one per stream), so this ends fast
    // once the store holds more steps than streams (and, from episode starts
    // only, in about an episode's length of draws); the bound guards an
    // empty set (the server then lets inserts through until one exists).
    for _ in 0..64 * len.max(16) {
        let slot = store.slot_of_age(rng.below(len as u64) as usize);
        let first = || store.flags[slot] & flags::FIRST != 0;
        if store.is_start(slot) && (starts == Starts::Anywhere || first()) {
            return Some(slot);
        }
    }
    None
}

/// Writes window `row` of `layout` starting at `start` into `out` (the
/// whole batch payload). Steps past the stream's chain are zero.
pub fn write_window(store: &SequenceStore, start: usize, row: usize, layout: &BatchLayout, out: &mut [f32]) {
    let (t, od, ad) = (layout.t, layout.obs_dim, layout.act_dim);
    let v = layout.view_mut(out).expect("batch buffer matches its layout");
    let base = row * t;
    // a_{t-1} of the first step: the stored previous step's action, when linked.
    let mut prev_action: Option<usize> = match store.prev[start] {
        NONE => None,
        p => Some(p as usize),
    };
    // The acting state the window starts from (zero-width without it).
    v.state[row * layout.state_dim..(row + 1) * layout.state_dim].copy_from_slice(store.state_at(start));
    let mut cur = start as u32;
    for j in 0..t {
        let k = base + j;
        let (obs, act, prev) = (k * od..(k + 1) * od, k * ad..(k + 1) * ad, k * ad..(k + 1) * ad);
        if cur == NONE {
            v.obs[obs].fill(0.0);
            v.action[act].fill(0.0);
            v.prev_action[prev].fill(0.0);
            for a in [&mut *v.reward, &mut *v.log_prob, &mut *v.terminated, &mut *v.truncated, &mut *v.mask, &mut *v.first] {
                a[k] = 0.0;
            }
            continue;
        }
        let c = cur as usize;
        let f = store.flags[c];
        let real = f & flags::FINAL_OBS == 0;
        v.obs[obs].copy_from_slice(&store.obs[c * od..(c + 1) * od]);
        v.action[act].copy_from_slice(&store.action[c * ad..(c + 1) * ad]);
        match prev_action {
            Some(p) if f & flags::FIRST == 0 => v.prev_action[prev].copy_from_slice(&store.action[p * ad..(p + 1) * ad]),
            _ => v.prev_action[prev].fill(0.0),
        }
        let bit = |b: u32| if f & b != 0 { 1.0 } else { 0.0 };
        v.reward[k] = store.reward[c];
        v.log_prob[k] = store.log_prob[c];
        v.terminated[k] = bit(flags::TERMINATED);
        v.truncated[k] = bit(flags::TRUNCATED);
        v.mask[k] = if real && store.trainable(c) { 1.0 } else { 0.0 };
        v.first[k] = bit(flags::FIRST);
        prev_action = Some(c);
        cur = store.next[c];
    }
}

/// Fills a whole batch: `layout.n` windows at uniform starts `from`.
/// Returns the start slots, or `None` when the store holds no such start.
pub fn sample_batch(store: &SequenceStore, rng: &mut Rng, layout: &BatchLayout, out: &mut [f32], from: Starts) -> Option<Vec<usize>> {
    assert_eq!(out.len(), layout.len(), "batch buffer does not match its layout");
    assert_eq!((layout.obs_dim, layout.act_dim, layout.state_dim), (store.dims().obs, store.dims().act, store.state_dim()));
    let mut starts = Vec::with_capacity(layout.n);
    for row in 0..layout.n {
        let s = sample_start(store, rng, from)?;
        write_window(store, s, row, layout, out);
        starts.push(s);
    }
    Some(starts)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::insert_step;
    use crate::store::Dims;
    use proto::wire::BatchArray;

    fn layout(n: usize, t: usize) -> BatchLayout {
        BatchLayout { n, t, obs_dim: 3, act_dim: 1, state_dim: 0 }
    }

    fn get(out: &[f32], l: &BatchLayout, name: &str, row: usize, j: usize, d: usize) -> f32 {
        let a = *BatchArray::ALL.iter().find(|a| a.name() == name).unwrap();
        let dim = a.width(l).unwrap_or(1);
        out[l.range(a).start + (row * l.t + j) * dim + d]
    }

    /// Property: over random episode lengths and stream interleavings, every
    /// sampled window stays in one stream and one episode, steps are
    /// consecutive, the step after the last carries the final observation
    /// with mask 0, and everything after is zero.
    #[test]
    fn windows_respect_streams_episodes_and_masks() {
        for seed in 0..40u64 {
            let mut rng = Rng::seed_from(seed);
            let cap = 50 + rng.below(300) as usize;
            let mut s = SequenceStore::new(cap, Dims { obs: 3, act: 1 });
            let streams = 1 + rng.below(4) as u32;
            // per stream: (episode, step, len)
            let mut st: Vec<(u64, u64, u64)> = (0..streams).map(|_| (0, 0, 1 + rng.below(12))).collect();
            for _ in 0..(cap * 2) {
                let a = rng.below(streams as u64) as u32;
                let (ep, step, len) = st[a as usize];
                insert_step(&mut s, a, 7, ep, step, len);
                st[a as usize] = if step == len { (ep + 1, 0, 1 + rng.below(12)) } else { (ep, step + 1, len) };
            }
            let l = layout(32, 1 + rng.below(10) as usize);
            let mut out = vec![f32::NAN; l.len()];
            sample_batch(&s, &mut rng, &l, &mut out, Starts::Anywhere).unwrap();
            for row in 0..l.n {
                let who = get(&out, &l, "obs", row, 0, 0);
                let ep = get(&out, &l, "obs", row, 0, 1);
                let step0 = get(&out, &l, "obs", row, 0, 2);
                assert_eq!(get(&out, &l, "mask", row, 0, 0), 1.0, "a window starts at a real step");
                assert_eq!(get(&out, &l, "first", row, 0, 0), (step0 == 0.0) as u8 as f32);
                let mut ended = false;
                let mut past_final = false;
                for j in 0..l.t {
                    let m = get(&out, &l, "mask", row, j, 0);
                    if past_final {
                        for name in ["obs", "action", "prev_action", "reward", "mask", "first"] {
                            assert_eq!(get(&out, &l, name, row, j, 0), 0.0, "{name} after the episode");
                        }
                        continue;
                    }
                    assert_eq!(get(&out, &l, "obs", row, j, 0), who, "window mixes streams");
                    assert_eq!(get(&out, &l, "obs", row, j, 1), ep, "window mixes episodes");
                    assert_eq!(get(&out, &l, "obs", row, j, 2), step0 + j as f32, "steps not consecutive");
                    if ended {
                        assert_eq!(m, 0.0, "final observation is masked");
                        past_final = true;
                        continue;
                    }
                    let next_is_padding = j + 1 < l.t && get(&out, &l, "obs", row, j + 1, 0) == 0.0;
                    if m == 0.0 {
                        // The stream's newest step: no successor stored yet,
                        // so it is not trained on, and padding follows.
                        assert!(j + 1 == l.t || next_is_padding, "a masked real step is the stream's newest");
                        past_final = true;
                        continue;
                    }
                    assert_eq!(m, 1.0);
                    assert!(!next_is_padding, "a trained step has its next observation in the window");
                    assert_eq!(get(&out, &l, "action", row, j, 0), step0 + j as f32 + 0.5);
                    if j > 0 {
                        assert_eq!(get(&out, &l, "prev_action", row, j, 0), step0 + j as f32 - 0.5);
                    }
                    ended = get(&out, &l, "truncated", row, j, 0) == 1.0;
                }
            }
        }
    }

    #[test]
    fn the_newest_step_of_a_live_stream_is_not_trained_until_its_successor_arrives() {
        let mut s = SequenceStore::new(64, Dims { obs: 3, act: 1 });
        for step in 0..3 {
            insert_step(&mut s, 0, 7, 0, step, 10);
        }
        let l = layout(1, 5);
        let mut out = vec![f32::NAN; l.len()];
        write_window(&s, 0, 0, &l, &mut out);
        let masks: Vec<f32> = (0..5).map(|j| get(&out, &l, "mask", 0, j, 0)).collect();
        assert_eq!(masks, [1.0, 1.0, 0.0, 0.0, 0.0], "step 2 has no o_3 yet");
        assert!(!s.is_start(2), "no window starts at a step that cannot be trained");
        insert_step(&mut s, 0, 7, 0, 3, 10);
        write_window(&s, 0, 0, &l, &mut out);
        assert_eq!(get(&out, &l, "mask", 0, 2, 0), 1.0, "trained once o_3 is stored");
        assert!(s.is_start(2));
    }

    #[test]
    fn first_step_prev_action_is_zero_and_mid_episode_is_linked() {
        let mut s = SequenceStore::new(64, Dims { obs: 3, act: 1 });
        for step in 0..=5 {
            insert_step(&mut s, 0, 0, 0, step, 5);
        }
        let l = layout(1, 3);
        let mut out = vec![0.0; l.len()];
        write_window(&s, 0, 0, &l, &mut out);
        assert_eq!(get(&out, &l, "prev_action", 0, 0, 0), 0.0);
        write_window(&s, 2, 0, &l, &mut out);
        assert_eq!(get(&out, &l, "prev_action", 0, 0, 0), 1.5);
        assert_eq!(get(&out, &l, "first", 0, 0, 0), 0.0);
    }

    /// Chi-square: start slots are uniform over valid starts.
    #[test]
    fn starts_are_uniform() {
        let mut s = SequenceStore::new(200, Dims { obs: 3, act: 1 });
        let mut step = 0;
        let mut ep = 0;
        for _ in 0..260 {
            insert_step(&mut s, 0, 0, ep, step, 9);
            if step == 9 {
                step = 0;
                ep += 1;
            } else {
                step += 1;
            }
        }
        let valid: Vec<usize> = (0..s.len()).map(|i| s.slot_of_age(i)).filter(|&x| s.is_start(x)).collect();
        let k = valid.len();
        let draws = 200 * k;
        let mut counts = vec![0u64; s.capacity()];
        let mut rng = Rng::seed_from(11);
        for _ in 0..draws {
            counts[sample_start(&s, &mut rng, Starts::Anywhere).unwrap()] += 1;
        }
        let expect = draws as f64 / k as f64;
        let chi2: f64 = valid.iter().map(|&v| (counts[v] as f64 - expect).powi(2) / expect).sum();
        // Invalid starts never drawn.
        let drawn_invalid: u64 = (0..s.capacity()).filter(|x| !valid.contains(x)).map(|x| counts[x]).sum();
        assert_eq!(drawn_invalid, 0);
        // df = k - 1 (~179); the 0.999 quantile is about k - 1 + 3.1 * sqrt(2 (k - 1)).
        let df = (k - 1) as f64;
        assert!(chi2 < df + 3.1 * (2.0 * df).sqrt(), "chi2 {chi2} for df {df}");
    }
    /// Property: from episode starts only, every window begins at an
    /// episode's first step, every stored episode whose first step is
    /// stored is drawn, and a store whose episodes' first steps were all
    /// evicted has no start.
    #[test]
    fn episode_windows_start_at_each_stored_episode_start_and_nowhere_else() {
        let mut s = SequenceStore::new(100, Dims { obs: 3, act: 1 });
        // Two streams, episodes of 7 and 10 steps (plus final observations),
        // 160 inserts: the oldest are evicted.
        let mut st = [(0u64, 0u64, 6u64), (0, 0, 9)];
        for i in 0..160 {
            let a = (i % 2) as usize;
            let (ep, step, len) = st[a];
            insert_step(&mut s, a as u32, 7, ep, step, len);
            st[a] = if step == len { (ep + 1, 0, len) } else { (ep, step + 1, len) };
        }
        let firsts: Vec<usize> =
            (0..s.len()).map(|i| s.slot_of_age(i)).filter(|&x| s.is_start(x) && s.flags[x] & flags::FIRST != 0).collect();
        assert!(firsts.len() >= 8, "{} episode starts stored", firsts.len());
        // The newest episodes' first steps are trainable: the store's count is theirs.
        assert_eq!(s.first_steps(), firsts.len());
        let mut rng = Rng::seed_from(5);
        let mut drawn = std::collections::BTreeSet::new();
        for _ in 0..200 * firsts.len() {
            let slot = sample_start(&s, &mut rng, Starts::EpisodeFirst).unwrap();
            assert!(firsts.contains(&slot), "slot {slot} is no stored episode start");
            drawn.insert(slot);
        }
        assert_eq!(drawn.len(), firsts.len(), "every stored episode start is drawn");
        let l = layout(16, 12);
        let mut out = vec![f32::NAN; l.len()];
        sample_batch(&s, &mut rng, &l, &mut out, Starts::EpisodeFirst).unwrap();
        for row in 0..l.n {
            assert_eq!((get(&out, &l, "obs", row, 0, 2), get(&out, &l, "first", row, 0, 0)), (0.0, 1.0), "row {row}");
        }
        // Only the tail of an episode stored: no start.
        let mut tail = SequenceStore::new(4, Dims { obs: 3, act: 1 });
        for step in 0..9 {
            insert_step(&mut tail, 0, 7, 0, step, 20);
        }
        assert!(sample_start(&tail, &mut rng, Starts::Anywhere).is_some());
        assert_eq!((tail.first_steps(), sample_start(&tail, &mut rng, Starts::EpisodeFirst)), (0, None));
    }
}
