//! Mixed precision: which number format the update's matrix products use.
//!
//! In bf16 the products (linear layers, convolutions, the LSTM's input and
//! recurrent gate products and its backward products, the bilinear InfoNCE
//! scores) take bf16 operands; everything that accumulates over updates or
//! steps stays f32: the master weights, their gradients, Adam's moments, the
//! EMA targets, the LSTM cell state, layer norms, every loss reduction,
//! and the last product of a scalar head (Q, V), whose value would
//! otherwise be rounded to bf16's spacing.
//! That is what `torch.autocast("cpu", dtype=torch.bfloat16)` does (which
//! leaves scalar heads in bf16), set per update: [`scoped`] sets the format for the calling thread while an
//! update runs, and the layers ask [`low`] for their operands. Acting (and
//! anything outside an update) stays f32.

use proto::choices::{Device, Precision};
use std::cell::Cell;
use tch::{Kind, Tensor};

thread_local! {
    static PRODUCTS: Cell<Kind> = const { Cell::new(Kind::Float) };
}

/// Environment variable that overrides what the CPU reports (`1`: has fast
/// bf16 products, `0`: has not), for tests and for CPUs whose flags lie.
pub const CPU_BF16_OVERRIDE: &str = "TCL_CPU_BF16";

/// The format the products of the current update use.
pub fn products() -> Kind {
    PRODUCTS.with(|p| p.get())
}

/// `x` in the products' format (the same tensor when it already is).
pub fn low(x: &Tensor) -> Tensor {
    let k = products();
    if x.kind() == k {
        x.shallow_clone()
    } else {
        x.to_kind(k)
    }
}

/// `x` in f32 (the same tensor when it already is).
pub fn full(x: &Tensor) -> Tensor {
    if x.kind() == Kind::Float {
        x.shallow_clone()
    } else {
        x.to_kind(Kind::Float)
    }
}

/// `a b` (2-D) with operands in the products' format and the result in f32.
pub fn mm(a: &Tensor, b: &Tensor) -> Tensor {
    full(&low(a).mm(&low(b)))
}

/// `acc += a b` (2-D, `acc` f32): fused in f32, a bf16 product added in bf16.
pub fn add_mm(acc: &mut Tensor, a: &Tensor, b: &Tensor) {
    if products() == Kind::Float {
        let _ = acc.addmm_(a, b);
    } else {
        let _ = acc.g_add_(&low(a).mm(&low(b)));
    }
}

/// `out = a b` batched (3-D, `out` f32), into `out`'s storage.
pub fn bmm_into(out: &Tensor, a: &Tensor, b: &Tensor) {
    if products() == Kind::Float {
        let _ = a.bmm_out(out, b);
    } else {
        out.shallow_clone().copy_(&low(a).bmm(&low(b)));
    }
}

/// `acc += a b` batched (3-D, `acc` f32).
pub fn add_bmm(acc: &mut Tensor, a: &Tensor, b: &Tensor) {
    if products() == Kind::Float {
        let _ = acc.baddbmm_(a, b);
    } else {
        let _ = acc.g_add_(&low(a).bmm(&low(b)));
    }
}

/// Runs `f` with the products in `p` (f32 or bf16) on this thread, and
/// restores the previous format after it, also when `f` panics.
pub fn scoped<T>(p: Precision, f: impl FnOnce() -> T) -> T {
    struct Restore(Kind);
    impl Drop for Restore {
        fn drop(&mut self) {
            PRODUCTS.with(|c| c.set(self.0));
        }
    }
    let kind = match p {
        Precision::Bf16 => Kind::BFloat16,
        Precision::F32 | Precision::Auto => Kind::Float,
    };
    let _restore = Restore(PRODUCTS.with(|c| c.replace(kind)));
    f()
}

/// What this CPU offers for bf16 products.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CpuBf16 {
    /// It has AMX-BF16 or AVX512-BF16 (or the override says so).
    pub fast: bool,
    /// The flags found, or the override, in words.
    pub why: String,
}

/// Reads the override, else the CPU flags of `/proc/cpuinfo` (Linux; other
/// systems report no fast bf16).
pub fn cpu_bf16() -> CpuBf16 {
    if let Ok(v) = std::env::var(CPU_BF16_OVERRIDE) {
        let fast = v.trim() == "1";
        return CpuBf16 { fast, why: format!("{CPU_BF16_OVERRIDE}={} says it has {}", v.trim(), if fast { "them" } else { "none" }) };
    }
    let flags = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("flags")).map(|l| l.to_string()))
        .unwrap_or_default();
    cpu_bf16_from_flags(&flags)
}

/// [`CpuBf16`] from a `flags` line of `/proc/cpuinfo`.
pub fn cpu_bf16_from_flags(flags: &str) -> CpuBf16 {
    let has = |f: &str| flags.split_whitespace().any(|x| x == f);
    let found: Vec<&str> = [("amx_bf16", "AMX-BF16"), ("avx512_bf16", "AVX512-BF16")]
        .into_iter()
        .filter(|(flag, _)| has(flag))
        .map(|(_, name)| name)
        .collect();
    if found.is_empty() {
        CpuBf16 { fast: false, why: "this CPU reports neither AMX-BF16 nor AVX512-BF16".into() }
    } else {
        CpuBf16 { fast: true, why: format!("this CPU has {}", found.join(" and ")) }
    }
}

/// The format an update runs in, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resolved {
    /// F32 or Bf16, never Auto.
    pub precision: Precision,
    /// Why, in words (`tcl config show` and the learner's log print it).
    pub why: String,
    /// A warning to print: bf16 asked on a CPU without fast bf16 products.
    pub warning: Option<String>,
}

/// Resolves `learner.precision` for `device` on a CPU described by `cpu`.
pub fn resolve(asked: Precision, device: Device, cpu: &CpuBf16) -> Resolved {
    let on = |precision, why: String| Resolved { precision, why, warning: None };
    match (asked, device) {
        (Precision::F32, _) => on(Precision::F32, "learner.precision = \"f32\"".into()),
        (Precision::Bf16, Device::Cuda) => on(Precision::Bf16, "learner.precision = \"bf16\" on CUDA".into()),
        (Precision::Bf16, Device::Cpu) if cpu.fast => {
            on(Precision::Bf16, format!("learner.precision = \"bf16\"; {}", cpu.why))
        }
        (Precision::Bf16, Device::Cpu) => Resolved {
            precision: Precision::Bf16,
            why: format!("learner.precision = \"bf16\"; {}", cpu.why),
            warning: Some(format!(
                "learner.precision = \"bf16\" but {}: bf16 products are emulated there and an update will be slower than in f32",
                cpu.why
            )),
        },
        (Precision::Auto, Device::Cuda) => on(Precision::Bf16, "auto: CUDA".into()),
        (Precision::Auto, Device::Cpu) if cpu.fast => on(Precision::Bf16, format!("auto: {}", cpu.why)),
        (Precision::Auto, Device::Cpu) => on(Precision::F32, format!("auto: {}", cpu.why)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_follows_the_cpu_flags_and_an_explicit_choice_wins() {
        let amx = cpu_bf16_from_flags("flags : fpu sse avx512f amx_bf16 amx_tile avx512_bf16");
        assert!(amx.fast && amx.why.contains("AMX-BF16 and AVX512-BF16"), "{amx:?}");
        let old = cpu_bf16_from_flags("flags : fpu sse avx2 avx512f");
        assert!(!old.fast);
        assert_eq!(resolve(Precision::Auto, Device::Cpu, &amx).precision, Precision::Bf16);
        assert_eq!(resolve(Precision::Auto, Device::Cpu, &old).precision, Precision::F32);
        assert_eq!(resolve(Precision::Auto, Device::Cuda, &old).precision, Precision::Bf16);
        assert_eq!(resolve(Precision::F32, Device::Cpu, &amx).precision, Precision::F32);
        let slow = resolve(Precision::Bf16, Device::Cpu, &old);
        assert_eq!(slow.precision, Precision::Bf16);
        assert!(slow.warning.as_deref().is_some_and(|w| w.contains("slower")), "{slow:?}");
        assert!(resolve(Precision::Bf16, Device::Cpu, &amx).warning.is_none());
    }

    #[test]
    fn the_scope_sets_the_format_for_its_thread_and_restores_it() {
        assert_eq!(products(), Kind::Float);
        scoped(Precision::Bf16, || {
            assert_eq!(products(), Kind::BFloat16);
            assert_eq!(std::thread::spawn(products).join().unwrap(), Kind::Float);
            let x = Tensor::ones([2], (Kind::Float, tch::Device::Cpu));
            assert_eq!(low(&x).kind(), Kind::BFloat16);
            assert_eq!(full(&low(&x)).kind(), Kind::Float);
        });
        assert_eq!(products(), Kind::Float);
        let r = std::panic::catch_unwind(|| scoped(Precision::Bf16, || panic!("inside")));
        assert!(r.is_err());
        assert_eq!(products(), Kind::Float);
    }
}
