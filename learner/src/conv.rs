//! The image encoder of TD3+TCL for pixel observations (the paper's f and g
//! are CNNs when the observation is an image).
//!
//! **Detection.** An env spec is an image spec ([`is_image_spec`]) when its
//! observation is a single field named `pixels`, `rgb` or `image` of
//! exactly `3 * 64 * 64` components: one 64x64 RGB frame as f32 in `[0, 1]`
//! in CHW order ([`IMAGE_CHW`]; `quadruped-walk-pixels` names its field
//! `pixels`). Any other spec — another name, or a pixel field of another
//! size — keeps the MLP encoders. The shape is fixed and not configurable.
//!
//! **Architecture** (DrQ-style, small enough for a CPU):
//! conv 3->32 (k3, s2) -> ReLU -> conv 32->32 (k3, s1) -> ReLU -> flatten
//! (32 x 29 x 29 = 26912), shared shape for f and g but separate weights.
//! f then has Linear(26912 -> z_dim) -> LayerNorm (learned gain and bias) ->
//! tanh; g concatenates the reward to the flattened features and runs its
//! usual MLP `[26912 + 1, hidden, d_k]`.
//!
//! The conv weights are ordinary entries of the group's [`GroupBuilder`]
//! (`{name}.conv0.w` `[32, 3, 3, 3]`, `{name}.conv0.b`, `{name}.conv1.*`),
//! views of the one flat buffer, so Adam, the EMA targets, checkpoints and
//! the acting snapshot (and its layout hash) treat them like any other.
//! Inputs of any leading shape `[.., 12288]` are run as one batch
//! `[rows, 3, 64, 64]`.

use crate::layers::{Linear, Mlp};
use crate::params::{GroupBuilder, Init};
use crate::precision::low;
use proto::spec::EnvSpec;
use tch::Tensor;

/// Channels, height, width of an image observation.
pub const IMAGE_CHW: [i64; 3] = [3, 64, 64];
/// Field names that mark an image observation.
pub const IMAGE_FIELD_NAMES: &[&str] = &["pixels", "rgb", "image"];
/// Channels of both conv layers.
pub const CONV_CHANNELS: i64 = 32;
/// (kernel, stride) of the conv layers, in order (no padding).
const CONV_LAYERS: [(i64, i64); 2] = [(3, 2), (3, 1)];
/// LayerNorm epsilon of f's output.
const LN_EPS: f64 = 1e-5;

/// Components of one image observation (12288).
pub fn image_numel() -> i64 {
    IMAGE_CHW.iter().product()
}

/// Is the observation of `spec` one 64x64 RGB image (see the module docs)?
pub fn is_image_spec(spec: &EnvSpec) -> bool {
    matches!(spec.obs.as_slice(), [f] if f.size as i64 == image_numel()
        && IMAGE_FIELD_NAMES.contains(&f.name.as_str()))
}

/// One conv layer, weights `[out, in, k, k]`, no padding.
#[derive(Debug)]
pub struct Conv2d {
    pub w: Tensor,
    pub b: Tensor,
    pub stride: i64,
}

impl Conv2d {
    /// Declares `{name}.w` and `{name}.b` (PyTorch's default bound
    /// 1/sqrt(in * k * k) for both).
    pub fn new(b: &mut GroupBuilder, name: &str, inp: i64, out: i64, k: i64, stride: i64) -> Self {
        let bound = 1.0 / ((inp * k * k) as f64).sqrt();
        let w = b.param(&format!("{name}.w"), &[out, inp, k, k], Init::Uniform(bound));
        let bias = b.param(&format!("{name}.b"), &[out], Init::Uniform(bound));
        Self { w, b: bias, stride }
    }

    /// `x [rows, in, H, W]` -> `[rows, out, H', W']`.
    /// In the update's number format ([`crate::precision`]), output too.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        low(x).conv2d(&low(&self.w), Some(&low(&self.b)), [self.stride, self.stride], [0, 0], [1, 1], 1)
    }
}

/// The conv layers (with ReLU after each) and the flatten.
#[derive(Debug)]
pub struct ConvTrunk {
    pub convs: Vec<Conv2d>,
}

impl ConvTrunk {
    /// Declares `{name}.conv0.*`, `{name}.conv1.*`.
    pub fn new(b: &mut GroupBuilder, name: &str) -> Self {
        let mut cin = IMAGE_CHW[0];
        let convs = CONV_LAYERS
            .iter()
            .enumerate()
            .map(|(i, &(k, s))| {
                let c = Conv2d::new(b, &format!("{name}.conv{i}"), cin, CONV_CHANNELS, k, s);
                cin = CONV_CHANNELS;
                c
            })
            .collect();
        Self { convs }
    }

    /// Width of the flattened features (32 * 29 * 29 = 26912).
    pub fn out_dim() -> i64 {
        let (mut h, mut w) = (IMAGE_CHW[1], IMAGE_CHW[2]);
        for (k, s) in CONV_LAYERS {
            h = (h - k) / s + 1;
            w = (w - k) / s + 1;
        }
        CONV_CHANNELS * h * w
    }

    /// `x [.., 12288]` (CHW) -> `[.., out_dim]`, in the update's number
    /// format ([`crate::precision`]).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let size = x.size();
        let lead = &size[..size.len() - 1];
        let rows: i64 = lead.iter().product();
        let mut h = x.reshape([rows, IMAGE_CHW[0], IMAGE_CHW[1], IMAGE_CHW[2]]);
        for c in &self.convs {
            // In place: the conv does not keep its output for backward.
            h = c.forward(&h).relu_();
        }
        let mut shape = lead.to_vec();
        shape.push(Self::out_dim());
        h.reshape(shape.as_slice())
    }

    /// Parameters in declaration order.
    pub fn params(&self) -> Vec<Tensor> {
        self.convs.iter().flat_map(|c| [c.w.shallow_clone(), c.b.shallow_clone()]).collect()
    }
}

/// f: z = f(o), an MLP on vector observations or the CNN on images.
#[derive(Debug)]
pub enum ObsEncoder {
    /// `{name}.l0 .. l{n-1}`: obs -> hidden -> z.
    Mlp(Mlp),
    /// `{name}.conv*`, `{name}.l0` (flat -> z), `{name}.ln.g`/`.b`; tanh out.
    Conv { trunk: ConvTrunk, out: Linear, ln_g: Tensor, ln_b: Tensor },
}

impl ObsEncoder {
    /// f `{name}` from `obs` components (an image when `image`) through
    /// `hidden` (MLP only) to `z`.
    pub fn new(b: &mut GroupBuilder, name: &str, image: bool, obs: i64, hidden: i64, z: i64) -> Self {
        if image {
            let trunk = ConvTrunk::new(b, name);
            let out = Linear::new(b, &format!("{name}.l0"), ConvTrunk::out_dim(), z);
            let ln_g = b.param(&format!("{name}.ln.g"), &[z], Init::Ones);
            let ln_b = b.param(&format!("{name}.ln.b"), &[z], Init::Zeros);
            ObsEncoder::Conv { trunk, out, ln_g, ln_b }
        } else {
            ObsEncoder::Mlp(Mlp::new(b, name, &[obs, hidden, z]))
        }
    }

    /// `[.., obs]` -> `[.., z]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        match self {
            ObsEncoder::Mlp(m) => m.forward(x),
            ObsEncoder::Conv { trunk, out, ln_g, ln_b } => {
                let y = out.forward(&trunk.forward(x));
                y.layer_norm([out.out], Some(ln_g), Some(ln_b), LN_EPS, false).tanh()
            }
        }
    }

    /// Every parameter, in declaration order (= the order of the `{name}.*`
    /// entries of the group).
    pub fn params(&self) -> Vec<Tensor> {
        match self {
            ObsEncoder::Mlp(m) => m.layers.iter().flat_map(|l| [l.w.shallow_clone(), l.b.shallow_clone()]).collect(),
            ObsEncoder::Conv { trunk, out, ln_g, ln_b } => {
                let mut v = trunk.params();
                v.extend([out.w.shallow_clone(), out.b.shallow_clone(), ln_g.shallow_clone(), ln_b.shallow_clone()]);
                v
            }
        }
    }
}

/// g: k = g(o, r), an MLP on `[o, r]`, or on `[conv(o), r]` for images.
#[derive(Debug)]
pub struct KeyNet {
    pub conv: Option<ConvTrunk>,
    pub mlp: Mlp,
}

impl KeyNet {
    /// Declares `{name}.conv*` (images only) and `{name}.l0, l1`.
    pub fn new(b: &mut GroupBuilder, name: &str, image: bool, obs: i64, hidden: i64, d_k: i64) -> Self {
        let conv = image.then(|| ConvTrunk::new(b, name));
        let feat = if image { ConvTrunk::out_dim() } else { obs };
        Self { conv, mlp: Mlp::new(b, name, &[feat + 1, hidden, d_k]) }
    }

    /// `obs [.., obs]`, `reward [..]` -> `[.., d_k]`.
    pub fn forward(&self, obs: &Tensor, reward: &Tensor) -> Tensor {
        let feat = match &self.conv {
            Some(c) => c.forward(obs),
            None => obs.shallow_clone(),
        };
        // In the features' format: the conv features stay in bf16 there.
        let r = reward.unsqueeze(-1).to_kind(feat.kind());
        self.mlp.forward(&Tensor::cat(&[feat, r], -1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn shapes_and_detection() {
        assert_eq!(ConvTrunk::out_dim(), 32 * 29 * 29);
        let mut spec = proto::spec::EnvSpec::boxed("p", 12288, 2);
        assert!(!is_image_spec(&spec), "field `o` is not an image");
        spec.obs[0].name = "pixels".into();
        assert!(is_image_spec(&spec));
        spec.obs[0].size = 12287;
        assert!(!is_image_spec(&spec));
        let mut b = GroupBuilder::new("e", Device::Cpu, 0);
        let f = ObsEncoder::new(&mut b, "f", true, 12288, 8, 5);
        let g = KeyNet::new(&mut b, "g", true, 12288, 8, 4);
        let _group = b.finish();
        let x = Tensor::rand([2, 3, 12288], (Kind::Float, Device::Cpu));
        assert_eq!(f.forward(&x).size(), [2, 3, 5]);
        assert_eq!(f.forward(&x.select(1, 0)).size(), [2, 5]);
        let r = Tensor::zeros([2, 3], (Kind::Float, Device::Cpu));
        assert_eq!(g.forward(&x, &r).size(), [2, 3, 4]);
        assert_eq!(f.params().len(), 8);
    }

    #[test]
    fn in_bf16_the_encoders_stay_close_to_f32_and_return_f32() {
        use proto::choices::Precision;
        let mut b = GroupBuilder::new("e", Device::Cpu, 1);
        let f = ObsEncoder::new(&mut b, "f", true, 12288, 8, 16);
        let g = KeyNet::new(&mut b, "g", true, 12288, 8, 4);
        let _group = b.finish();
        let x = Tensor::rand([2, 3, 12288], (Kind::Float, Device::Cpu));
        let r = Tensor::ones([2, 3], (Kind::Float, Device::Cpu));
        let (z, k) = (f.forward(&x), g.forward(&x, &r));
        let (zb, kb) = crate::precision::scoped(Precision::Bf16, || (f.forward(&x), g.forward(&x, &r)));
        assert_eq!((zb.kind(), kb.kind()), (Kind::Float, Kind::Float));
        for (a, b) in [(&z, &zb), (&k, &kb)] {
            let d = (a - b).abs().max().double_value(&[]);
            let scale = a.abs().max().double_value(&[]);
            assert!(d > 0.0 && d < 0.05 * scale, "bf16 differs by {d} at scale {scale}");
        }
    }
}
