//! The batch payload (replay -> learner): N windows of T steps as ten
//! arrays in one flat `[f32]`. [`BatchArray`] names the arrays once, in
//! payload order; [`BatchLayout`] says where each lies; [`BatchArrays`]
//! holds one value per array, so the sampler writes through a
//! [`BatchViewMut`] and the learner reads a [`BatchView`] by field name.
//!
//! All arrays are `[n, t, width]`, row-major; flags are 0.0 / 1.0.
//! - `obs`, `action`: o_t, a_t; `reward`: r_{t+1}.
//! - `prev_action`: a_{t-1} (zero at an episode's first step).
//! - `log_prob`: the behaviour policy's log pi(a_t|o_t) as the actor sent it
//!   (0 where the action was not sampled from the policy).
//! - `terminated`, `truncated`: the episode ended after this step.
//! - `mask`: 1 where the step is a real step (action and reward valid). The
//!   step after an episode's last one carries its final observation with
//!   mask 0; past it everything is 0. The next observation of step j is
//!   `obs[j + 1]`.
//! - `first`: 1 where the step is its episode's first (zero LSTM state).
//! - `state`: per window, not per step (`[n, state_dim]`): the acting
//!   policy's recurrent state before the window's first step, as the actor
//!   sent it (`learner.initial_state = "stored"`; zero-width otherwise).

use super::BatchHeader;
use std::ops::Range;

/// One array of a batch payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BatchArray {
    Obs,
    Action,
    PrevAction,
    Reward,
    LogProb,
    Terminated,
    Truncated,
    Mask,
    First,
    State,
}

impl BatchArray {
    /// Every array, in payload order.
    pub const ALL: [BatchArray; 10] = [
        BatchArray::Obs,
        BatchArray::Action,
        BatchArray::PrevAction,
        BatchArray::Reward,
        BatchArray::LogProb,
        BatchArray::Terminated,
        BatchArray::Truncated,
        BatchArray::Mask,
        BatchArray::First,
        BatchArray::State,
    ];

    /// The array's name (as in errors and in [`BatchArrays`]' fields).
    pub fn name(self) -> &'static str {
        match self {
            BatchArray::Obs => "obs",
            BatchArray::Action => "action",
            BatchArray::PrevAction => "prev_action",
            BatchArray::Reward => "reward",
            BatchArray::LogProb => "log_prob",
            BatchArray::Terminated => "terminated",
            BatchArray::Truncated => "truncated",
            BatchArray::Mask => "mask",
            BatchArray::First => "first",
            BatchArray::State => "state",
        }
    }

    /// One value set per window rather than per step.
    pub fn per_window(self) -> bool {
        self == BatchArray::State
    }

    /// Floats per step (per window for [`BatchArray::State`]):
    /// `obs_dim`, `act_dim`, `state_dim`, or `None` for one scalar.
    pub fn width(self, l: &BatchLayout) -> Option<usize> {
        match self {
            BatchArray::Obs => Some(l.obs_dim),
            BatchArray::Action | BatchArray::PrevAction => Some(l.act_dim),
            BatchArray::State => Some(l.state_dim),
            _ => None,
        }
    }

    /// A 0/1 flag array.
    pub fn is_flag(self) -> bool {
        matches!(self, BatchArray::Terminated | BatchArray::Truncated | BatchArray::Mask | BatchArray::First)
    }
}

/// One `T` per batch array, by name.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BatchArrays<T> {
    pub obs: T,
    pub action: T,
    pub prev_action: T,
    pub reward: T,
    pub log_prob: T,
    pub terminated: T,
    pub truncated: T,
    pub mask: T,
    pub first: T,
    pub state: T,
}

/// A batch payload split into its arrays.
pub type BatchView<'a> = BatchArrays<&'a [f32]>;
/// A batch payload split into its arrays, for writing.
pub type BatchViewMut<'a> = BatchArrays<&'a mut [f32]>;

impl<T> BatchArrays<T> {
    /// From the values in payload order ([`BatchArray::ALL`]).
    pub fn from_array([obs, action, prev_action, reward, log_prob, terminated, truncated, mask, first, state]: [T; 10]) -> Self {
        BatchArrays { obs, action, prev_action, reward, log_prob, terminated, truncated, mask, first, state }
    }

    /// The values in payload order.
    pub fn into_array(self) -> [T; 10] {
        [self.obs, self.action, self.prev_action, self.reward, self.log_prob, self.terminated, self.truncated, self.mask, self.first, self.state]
    }

    /// One value per array.
    pub fn from_fn(mut f: impl FnMut(BatchArray) -> T) -> Self {
        Self::from_array(BatchArray::ALL.map(&mut f))
    }

    /// Each value through `f`, with its array.
    pub fn map<U>(self, mut f: impl FnMut(BatchArray, T) -> U) -> BatchArrays<U> {
        let mut names = BatchArray::ALL.into_iter();
        BatchArrays::from_array(self.into_array().map(|x| f(names.next().expect("ten arrays"), x)))
    }

    /// Each value through a fallible `f`; the first error wins.
    pub fn try_map<U, E>(self, mut f: impl FnMut(BatchArray, T) -> Result<U, E>) -> Result<BatchArrays<U>, E> {
        let mut out: [Option<U>; 10] = Default::default();
        for ((a, x), o) in BatchArray::ALL.into_iter().zip(self.into_array()).zip(out.iter_mut()) {
            *o = Some(f(a, x)?);
        }
        Ok(BatchArrays::from_array(out.map(|o| o.expect("filled above"))))
    }

    /// References to the values, with their arrays.
    pub fn as_ref(&self) -> BatchArrays<&T> {
        BatchArrays {
            obs: &self.obs,
            action: &self.action,
            prev_action: &self.prev_action,
            reward: &self.reward,
            log_prob: &self.log_prob,
            terminated: &self.terminated,
            truncated: &self.truncated,
            mask: &self.mask,
            first: &self.first,
            state: &self.state,
        }
    }

    /// `(array, value)` pairs in payload order.
    pub fn iter(&self) -> impl Iterator<Item = (BatchArray, &T)> {
        BatchArray::ALL.into_iter().zip(self.as_ref().into_array())
    }
}

/// Where each array of a batch lies in its flat payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchLayout {
    pub n: usize,
    pub t: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Floats of each window's initial acting state (0 = none).
    pub state_dim: usize,
}

/// A payload whose length is not its layout's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("batch payload of {got} floats, its layout {layout:?} needs {want}")]
pub struct LayoutMismatch {
    pub got: usize,
    pub want: usize,
    pub layout: BatchLayout,
}

impl BatchLayout {
    /// Floats of array `a`.
    pub fn array_len(&self, a: BatchArray) -> usize {
        let per = if a.per_window() { self.n } else { self.n * self.t };
        per * a.width(self).unwrap_or(1)
    }

    /// Float range of array `a` in the payload.
    pub fn range(&self, a: BatchArray) -> Range<usize> {
        let start: usize = BatchArray::ALL.iter().take_while(|&&b| b != a).map(|&b| self.array_len(b)).sum();
        start..start + self.array_len(a)
    }

    /// Total floats of the payload.
    pub fn len(&self) -> usize {
        BatchArray::ALL.iter().map(|&a| self.array_len(a)).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn of_header(h: &BatchHeader) -> BatchLayout {
        BatchLayout { n: h.n as usize, t: h.t as usize, obs_dim: h.obs_dim as usize, act_dim: h.act_dim as usize, state_dim: h.state_dim as usize }
    }

    fn check(&self, got: usize) -> Result<(), LayoutMismatch> {
        if got == self.len() {
            Ok(())
        } else {
            Err(LayoutMismatch { got, want: self.len(), layout: *self })
        }
    }

    /// `payload` split into its arrays.
    pub fn view<'a>(&self, payload: &'a [f32]) -> Result<BatchView<'a>, LayoutMismatch> {
        self.check(payload.len())?;
        let mut rest = payload;
        Ok(BatchArrays::from_fn(|a| {
            let (head, tail) = rest.split_at(self.array_len(a));
            rest = tail;
            head
        }))
    }

    /// `payload` split into its arrays, for writing.
    pub fn view_mut<'a>(&self, payload: &'a mut [f32]) -> Result<BatchViewMut<'a>, LayoutMismatch> {
        self.check(payload.len())?;
        let mut rest = payload;
        Ok(BatchArrays::from_fn(|a| {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(self.array_len(a));
            rest = tail;
            head
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_tiles_the_payload_in_array_order() {
        let l = BatchLayout { n: 3, t: 4, obs_dim: 5, act_dim: 2, state_dim: 6 };
        let mut end = 0;
        for a in BatchArray::ALL {
            let r = l.range(a);
            assert_eq!(r.start, end, "{}", a.name());
            let per = if a.per_window() { 3 } else { 3 * 4 };
            assert_eq!(r.len(), per * a.width(&l).unwrap_or(1));
            end = r.end;
        }
        assert_eq!(end, l.len());
        assert_eq!(l.len(), 12 * (5 + 2 + 2 + 6) + 3 * 6);
    }

    #[test]
    fn views_are_the_ranges_and_names_match_fields() {
        let l = BatchLayout { n: 2, t: 3, obs_dim: 4, act_dim: 1, state_dim: 0 };
        let mut p: Vec<f32> = (0..l.len()).map(|i| i as f32).collect();
        {
            let v = l.view(&p).unwrap();
            for (a, s) in v.iter() {
                assert_eq!(*s, &p[l.range(a)], "{}", a.name());
            }
            assert_eq!(v.mask, &p[l.range(BatchArray::Mask)]);
        }
        let w = l.view_mut(&mut p).unwrap();
        w.first.fill(-1.0);
        w.obs[0] = 99.0;
        assert!(p[l.range(BatchArray::First)].iter().all(|&x| x == -1.0));
        assert_eq!(p[0], 99.0);
        assert_eq!(p[l.range(BatchArray::Mask)].last(), Some(&((l.range(BatchArray::Mask).end - 1) as f32)));
        let names: Vec<&str> = BatchArrays::from_fn(|a| a.name()).into_array().to_vec();
        assert_eq!(names, ["obs", "action", "prev_action", "reward", "log_prob", "terminated", "truncated", "mask", "first", "state"]);
    }

    #[test]
    fn a_payload_of_the_wrong_length_is_refused() {
        let l = BatchLayout { n: 2, t: 3, obs_dim: 4, act_dim: 1, state_dim: 0 };
        let p = vec![0.0; l.len() - 1];
        let e = l.view(&p).unwrap_err();
        assert_eq!((e.got, e.want), (l.len() - 1, l.len()));
        assert!(e.to_string().contains("needs"), "{e}");
    }

    #[test]
    fn try_map_stops_at_the_first_error() {
        let r: Result<BatchArrays<u8>, &str> = BatchArrays::from_fn(|a| a).try_map(|a, _| if a == BatchArray::Reward { Err("reward") } else { Ok(1) });
        assert_eq!(r.unwrap_err(), "reward");
    }
}
