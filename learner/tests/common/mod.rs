//! Helpers shared by the learner's integration tests.
#![allow(dead_code)]

use learner::Learner;
use std::collections::HashMap;
use tch::Tensor;

/// Names of the tensors that differ between two parameter maps, sorted.
pub fn changed(before: &HashMap<String, Tensor>, after: &HashMap<String, Tensor>) -> Vec<String> {
    let mut v: Vec<String> = before.iter().filter(|(k, t)| !t.equal(&after[*k])).map(|(k, _)| k.clone()).collect();
    v.sort();
    v
}

/// A deep copy of every state tensor (online, targets, optimiser).
pub fn state(l: &Learner) -> Vec<(String, Tensor)> {
    l.state_tensors().into_iter().map(|(n, t)| (n, t.copy())).collect()
}

/// Same names, bit-identical tensors.
pub fn assert_bit_equal(a: &[(String, Tensor)], b: &[(String, Tensor)]) {
    assert_eq!(a.len(), b.len());
    for ((na, ta), (nb, tb)) in a.iter().zip(b) {
        assert_eq!(na, nb);
        assert!(ta.equal(tb), "{na} differs");
    }
}
