//! Parameter groups: every network's tensors live as views into one flat f32
//! buffer per group (encoder, critic, actor, acting).
//!
//! A flat buffer makes the whole-group operations single tensor ops: the Adam
//! step, the EMA of a target (`lerp_`), publishing a snapshot (one copy) and
//! loading one. Layers hold shallow clones of their parameter tensors; after
//! [`GroupBuilder::finish`] those tensors are views into the group's buffer,
//! so writing the buffer changes what every layer computes with.

use crate::rng::{stream_id, SplitMix64};
use tch::{Device, Kind, Tensor};

/// How a parameter is initialised.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// Uniform in `(-bound, bound)` (PyTorch's default for Linear and LSTM
    /// uses bound = 1/sqrt(fan_in) resp. 1/sqrt(hidden)).
    Uniform(f64),
    /// All zeros.
    Zeros,
    /// All ones (LayerNorm gains).
    Ones,
}

/// One tensor of a group: its name, shape and place in the flat buffer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamEntry {
    pub name: String,
    pub shape: Vec<i64>,
    pub offset: i64,
    pub numel: i64,
}

/// Collects the parameters of a group while the layers are built.
pub struct GroupBuilder {
    name: String,
    device: Device,
    entries: Vec<(String, Vec<i64>)>,
    tensors: Vec<Tensor>,
    rng: SplitMix64,
}

impl GroupBuilder {
    /// A builder for the group `name` whose buffer will live on `device`;
    /// initial values come from the stream (seed, name).
    pub fn new(name: &str, device: Device, seed: u64) -> Self {
        let rng = SplitMix64::new(seed, stream_id(name));
        Self { name: name.to_string(), device, entries: Vec::new(), tensors: Vec::new(), rng }
    }

    /// Declares a parameter and returns its tensor. Values are drawn on the
    /// CPU from the group's own stream (so a seed gives the same network on
    /// every device and thread). Names must be unique within the group.
    pub fn param(&mut self, name: &str, shape: &[i64], init: Init) -> Tensor {
        assert!(
            !self.entries.iter().any(|(n, _)| n == name),
            "parameter `{name}` declared twice in group `{}`",
            self.name
        );
        let numel: i64 = shape.iter().product();
        let t = match init {
            Init::Uniform(bound) => {
                Tensor::from_slice(&self.rng.uniform(numel as usize, -bound as f32, bound as f32)).view(shape)
            }
            Init::Zeros => Tensor::zeros(shape, (Kind::Float, Device::Cpu)),
            Init::Ones => Tensor::ones(shape, (Kind::Float, Device::Cpu)),
        };
        self.entries.push((name.to_string(), shape.to_vec()));
        self.tensors.push(t.shallow_clone());
        t
    }

    /// Number of parameters declared so far.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// No parameter declared yet?
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Moves every declared parameter into one flat buffer on the device and
    /// turns the layers' tensors into trainable views of it.
    pub fn finish(self) -> ParamGroup {
        let mut offset = 0;
        let mut entries = Vec::with_capacity(self.entries.len());
        for (name, shape) in self.entries {
            let numel: i64 = shape.iter().product();
            entries.push(ParamEntry { name, shape, offset, numel });
            offset += numel;
        }
        let flat = if self.tensors.is_empty() {
            Tensor::zeros([0], (Kind::Float, self.device))
        } else {
            let pieces: Vec<Tensor> = self.tensors.iter().map(|t| t.reshape([-1])).collect();
            Tensor::cat(&pieces, 0).to_device(self.device)
        };
        let mut tensors = self.tensors;
        for (t, e) in tensors.iter_mut().zip(&entries) {
            let view = flat.narrow(0, e.offset, e.numel).view(e.shape.as_slice());
            t.set_data(&view);
            let _ = t.set_requires_grad(true);
        }
        ParamGroup { name: self.name, flat, entries, tensors }
    }
}

/// A finished group: the flat buffer and the named views into it.
pub struct ParamGroup {
    name: String,
    flat: Tensor,
    entries: Vec<ParamEntry>,
    tensors: Vec<Tensor>,
}

impl ParamGroup {
    /// The group's name (`encoder`, `critic`, `actor`, `acting`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The flat buffer (no gradient tracking; write it under `no_grad`).
    pub fn flat(&self) -> &Tensor {
        &self.flat
    }

    /// The entries in buffer order.
    pub fn entries(&self) -> &[ParamEntry] {
        &self.entries
    }

    /// The trainable views, in buffer order.
    pub fn tensors(&self) -> &[Tensor] {
        &self.tensors
    }

    /// Number of floats.
    pub fn numel(&self) -> i64 {
        self.flat.size()[0]
    }

    /// Floats of the entries `0..count` (a group's prefix).
    pub fn prefix_numel(&self, count: usize) -> i64 {
        self.entries[..count].iter().map(|e| e.numel).sum()
    }

    /// Index of the entry called `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.entries.iter().position(|e| e.name == name)
    }

    /// (name, shape) of every entry, in buffer order.
    pub fn layout(&self) -> Vec<(String, Vec<i64>)> {
        self.entries.iter().map(|e| (e.name.clone(), e.shape.clone())).collect()
    }

    /// Overwrites the buffer with `src` (same layout).
    pub fn copy_from(&self, src: &ParamGroup) {
        assert_eq!(self.entries, src.entries, "copy between groups of different layouts");
        tch::no_grad(|| self.flat.shallow_clone().copy_(&src.flat));
    }

    /// Concatenates per-entry gradients (undefined = zeros) into one flat
    /// tensor in buffer order.
    pub fn flatten_grads(&self, grads: &[Option<Tensor>]) -> Tensor {
        assert_eq!(grads.len(), self.entries.len());
        let pieces: Vec<Tensor> = grads
            .iter()
            .zip(&self.entries)
            .map(|(g, e)| match g {
                Some(g) if g.defined() => g.reshape([-1]),
                _ => Tensor::zeros([e.numel], (Kind::Float, self.flat.device())),
            })
            .collect();
        if pieces.is_empty() {
            Tensor::zeros([0], (Kind::Float, self.flat.device()))
        } else {
            Tensor::cat(&pieces, 0)
        }
    }
}

/// The (name, shape) list of several groups' entries, as
/// `proto::wire::layout_hash` wants it.
pub fn layout_hash(layout: &[(String, Vec<i64>)]) -> u64 {
    proto::wire::layout_hash(layout.iter().map(|(n, s)| (n.as_str(), s.as_slice())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layers_see_writes_to_the_flat_buffer() {
        let mut b = GroupBuilder::new("g", Device::Cpu, 0);
        let w = b.param("w", &[2, 3], Init::Uniform(1.0));
        let bias = b.param("b", &[3], Init::Zeros);
        let g = b.finish();
        assert_eq!(g.numel(), 9);
        assert_eq!(g.entries()[1].offset, 6);
        assert!(w.requires_grad() && bias.requires_grad());
        let src = Tensor::arange(9, (Kind::Float, Device::Cpu));
        tch::no_grad(|| g.flat().shallow_clone().copy_(&src));
        assert_eq!(Vec::<f32>::try_from(w.reshape([-1])).unwrap(), vec![0., 1., 2., 3., 4., 5.]);
        assert_eq!(Vec::<f32>::try_from(&bias).unwrap(), vec![6., 7., 8.]);
        // Gradients reach the views as leaves.
        let loss = (w.sum(None) * 2.0) + bias.sum(None);
        let grads = Tensor::run_backward(&[loss], &[&w, &bias], false, false);
        let flat = g.flatten_grads(&[Some(grads[0].shallow_clone()), None]);
        assert_eq!(Vec::<f32>::try_from(&flat).unwrap(), vec![2., 2., 2., 2., 2., 2., 0., 0., 0.]);
    }
}
