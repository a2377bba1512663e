//! The driver protocol, version [`PROTOCOL_VERSION`]: framing, the
//! messages, and their parsing with errors that name the field. PLUGIN.md
//! at the workspace root is the specification a driver author reads; this
//! module is its implementation on the actor's side.
//!
//! Framing: every message is a frame of a 4-byte little-endian unsigned
//! length `n` (1 ..= [`MAX_FRAME_BYTES`]) followed by `n` bytes of UTF-8
//! JSON holding one object with a string member `type`.

use std::io::{self, Read, Write};

use proto::spec::{EnvSpec, ObsField};

use super::json::{self, Json};
use crate::env::Info;

/// The protocol version this actor speaks. A driver announcing another in
/// its `hello` is refused with an error naming both.
pub const PROTOCOL_VERSION: u32 = 1;

/// The largest frame body either side may send (64 MiB).
pub const MAX_FRAME_BYTES: u32 = 64 << 20;

/// A frame that could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("the stream ended inside a frame ({got} of {expected} bytes of the {part})")]
    Truncated { part: &'static str, expected: usize, got: usize },
    #[error("frame length {0} is outside 1..={MAX_FRAME_BYTES} (the first 4 bytes of a frame are its body length, u32 little-endian; was something printed to stdout?)")]
    Length(u32),
    #[error("frame body is not UTF-8 (at byte {0})")]
    NotUtf8(usize),
    #[error("reading the driver's stdout failed: {0}")]
    Io(String),
}

fn read_full(r: &mut impl Read, buf: &mut [u8], part: &'static str) -> Result<usize, FrameError> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(FrameError::Io(e.to_string())),
        }
    }
    if got != 0 && got < buf.len() {
        return Err(FrameError::Truncated { part, expected: buf.len(), got });
    }
    Ok(got)
}

/// Reads one frame's body; `Ok(None)` at a clean end of stream (between
/// frames).
pub fn read_frame(r: &mut impl Read) -> Result<Option<String>, FrameError> {
    let mut len = [0u8; 4];
    if read_full(r, &mut len, "length prefix")? == 0 {
        return Ok(None);
    }
    let n = u32::from_le_bytes(len);
    if n == 0 || n > MAX_FRAME_BYTES {
        return Err(FrameError::Length(n));
    }
    let mut body = vec![0u8; n as usize];
    if read_full(r, &mut body, "body")? == 0 {
        return Err(FrameError::Truncated { part: "body", expected: n as usize, got: 0 });
    }
    String::from_utf8(body).map(Some).map_err(|e| FrameError::NotUtf8(e.utf8_error().valid_up_to()))
}

/// Writes one frame (length prefix and body) and flushes.
pub fn write_frame(w: &mut impl Write, body: &str) -> io::Result<()> {
    let mut buf = Vec::with_capacity(4 + body.len());
    buf.extend_from_slice(&(body.len() as u32).to_le_bytes());
    buf.extend_from_slice(body.as_bytes());
    w.write_all(&buf)?;
    w.flush()
}

/// A frame as bytes (length prefix and body).
pub fn frame_bytes(body: &str) -> Vec<u8> {
    let mut buf = Vec::with_capacity(4 + body.len());
    buf.extend_from_slice(&(body.len() as u32).to_le_bytes());
    buf.extend_from_slice(body.as_bytes());
    buf
}

// ---------------------------------------------------------------------------
// Actor -> driver.

/// `{"type":"reset","id":N,"seed":S[,"state":[...]]}`.
pub fn reset_request(id: u64, seed: u64, state: Option<&[f64]>) -> String {
    let mut s = format!("{{\"type\":\"reset\",\"id\":{id},\"seed\":{seed}");
    if let Some(state) = state {
        s.push_str(",\"state\":");
        json::write_f64s(&mut s, state.iter().copied());
    }
    s.push('}');
    s
}

/// `{"type":"step","id":N,"action":[...]}`; each f32 is written as the
/// f64 of the same value, so a parser reading doubles gets it exactly.
pub fn step_request(id: u64, action: &[f32]) -> String {
    let mut s = format!("{{\"type\":\"step\",\"id\":{id},\"action\":");
    json::write_f64s(&mut s, action.iter().map(|&a| a as f64));
    s.push('}');
    s
}

/// `{"type":"safe_stop","reason":"..."}` (no reply).
pub fn safe_stop_request(reason: &str) -> String {
    let mut s = String::from("{\"type\":\"safe_stop\",\"reason\":");
    json::write_str(&mut s, reason);
    s.push('}');
    s
}

/// `{"type":"close"}` (no reply; the driver stops and exits).
pub fn close_request() -> String {
    "{\"type\":\"close\"}".into()
}

// ---------------------------------------------------------------------------
// Driver -> actor.

/// A message that does not follow the protocol: which message, which field
/// (empty: the message as a whole), and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{context}: {}{problem}", if .field.is_empty() { String::new() } else { format!("field \"{}\": ", .field) })]
pub struct ProtocolError {
    pub context: String,
    pub field: String,
    pub problem: String,
}

/// The envelope of a driver message: its `type`, its `id` if any, and the
/// whole object.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    pub kind: String,
    pub id: Option<u64>,
    pub body: Json,
}

/// The driver's first message.
#[derive(Debug, Clone, PartialEq)]
pub struct Hello {
    pub protocol: u64,
    pub spec: EnvSpec,
    /// Free text naming the driver (for logs).
    pub driver: Option<String>,
}

/// A reply to `reset`.
#[derive(Debug, Clone, PartialEq)]
pub struct ResetReply {
    pub obs: Vec<f32>,
    pub info: Info,
    /// The initial state the episode started from, where the driver reports it.
    pub state: Option<Vec<f64>>,
}

/// A reply to `step`.
#[derive(Debug, Clone, PartialEq)]
pub struct StepReply {
    pub obs: Vec<f32>,
    pub reward: f32,
    pub terminated: bool,
    pub truncated: bool,
    pub info: Info,
}

/// Reads values of one message, naming fields by their path in errors.
struct Reader<'a> {
    context: &'a str,
}

impl Reader<'_> {
    fn err(&self, field: &str, problem: impl Into<String>) -> ProtocolError {
        ProtocolError { context: self.context.to_string(), field: field.to_string(), problem: problem.into() }
    }

    fn expected(&self, field: &str, what: &str, got: &Json) -> ProtocolError {
        self.err(field, format!("expected {what}, got {}", got.describe()))
    }

    fn member<'j>(&self, obj: &'j Json, parent: &str, key: &str) -> Option<(&'j Json, String)> {
        let path = if parent.is_empty() { key.to_string() } else { format!("{parent}.{key}") };
        obj.get(key).map(|v| (v, path))
    }

    fn required<'j>(&self, obj: &'j Json, parent: &str, key: &str) -> Result<(&'j Json, String), ProtocolError> {
        let path = if parent.is_empty() { key.to_string() } else { format!("{parent}.{key}") };
        match obj.get(key) {
            Some(v) => Ok((v, path)),
            None => Err(self.err(&path, "is missing")),
        }
    }

    fn f64(&self, v: &Json, path: &str) -> Result<f64, ProtocolError> {
        match v {
            Json::Num(t) => {
                let x: f64 = t.parse().map_err(|_| self.expected(path, "a number", v))?;
                if x.is_finite() {
                    Ok(x)
                } else {
                    Err(self.err(path, format!("{t} is out of range")))
                }
            }
            _ => Err(self.expected(path, "a number", v)),
        }
    }

    fn f32(&self, v: &Json, path: &str) -> Result<f32, ProtocolError> {
        let x = self.f64(v, path)?;
        let y = x as f32;
        if y.is_finite() {
            Ok(y)
        } else {
            Err(self.err(path, format!("{x:e} does not fit in a 32-bit float")))
        }
    }

    fn u64(&self, v: &Json, path: &str) -> Result<u64, ProtocolError> {
        match v {
            Json::Num(t) if t.bytes().all(|b| b.is_ascii_digit()) => {
                t.parse().map_err(|_| self.err(path, format!("{t} does not fit in an unsigned 64-bit integer")))
            }
            _ => Err(self.expected(path, "a non-negative integer", v)),
        }
    }

    fn u32(&self, v: &Json, path: &str) -> Result<u32, ProtocolError> {
        let x = self.u64(v, path)?;
        u32::try_from(x).map_err(|_| self.err(path, format!("{x} does not fit in an unsigned 32-bit integer")))
    }

    fn bool(&self, v: &Json, path: &str) -> Result<bool, ProtocolError> {
        match v {
            Json::Bool(b) => Ok(*b),
            _ => Err(self.expected(path, "true or false", v)),
        }
    }

    fn str<'j>(&self, v: &'j Json, path: &str) -> Result<&'j str, ProtocolError> {
        match v {
            Json::Str(s) => Ok(s),
            _ => Err(self.expected(path, "a string", v)),
        }
    }

    fn array<'j>(&self, v: &'j Json, path: &str) -> Result<&'j [Json], ProtocolError> {
        match v {
            Json::Arr(a) => Ok(a),
            _ => Err(self.expected(path, "an array", v)),
        }
    }

    fn object<'j>(&self, v: &'j Json, path: &str) -> Result<&'j Json, ProtocolError> {
        match v {
            Json::Obj(_) => Ok(v),
            _ => Err(self.expected(path, "an object", v)),
        }
    }

    /// An array of `expected` numbers (`what` says what the length is).
    fn f32s(&self, v: &Json, path: &str, expected: usize, what: &str) -> Result<Vec<f32>, ProtocolError> {
        let a = self.array(v, path)?;
        if a.len() != expected {
            return Err(self.err(path, format!("expected {expected} numbers ({what}), got {}", a.len())));
        }
        a.iter().enumerate().map(|(i, x)| self.f32(x, &format!("{path}[{i}]"))).collect()
    }

    fn f64s(&self, v: &Json, path: &str, expected: usize, what: &str) -> Result<Vec<f64>, ProtocolError> {
        let a = self.array(v, path)?;
        if a.len() != expected {
            return Err(self.err(path, format!("expected {expected} numbers ({what}), got {}", a.len())));
        }
        a.iter().enumerate().map(|(i, x)| self.f64(x, &format!("{path}[{i}]"))).collect()
    }

    /// A bound: a number, or null for unbounded (`-inf` for low, `+inf` for high).
    fn bound(&self, v: &Json, path: &str, unbounded: f32) -> Result<f32, ProtocolError> {
        match v {
            Json::Null => Ok(unbounded),
            _ => self.f32(v, path).map_err(|e| ProtocolError { problem: format!("{} (or null for unbounded)", e.problem), ..e }),
        }
    }

    fn layout(&self, v: &Json, path: &str) -> Result<Vec<ObsField>, ProtocolError> {
        let a = self.array(v, path)?;
        let mut out = Vec::with_capacity(a.len());
        for (i, f) in a.iter().enumerate() {
            let p = format!("{path}[{i}]");
            let f = self.object(f, &p)?;
            let (name, np) = self.required(f, &p, "name")?;
            let (size, sp) = self.required(f, &p, "size")?;
            let (low, lp) = self.required(f, &p, "low")?;
            let (high, hp) = self.required(f, &p, "high")?;
            out.push(ObsField {
                name: self.str(name, &np)?.to_string(),
                size: self.u32(size, &sp)? as usize,
                low: self.bound(low, &lp, f32::NEG_INFINITY)?,
                high: self.bound(high, &hp, f32::INFINITY)?,
            });
        }
        Ok(out)
    }

    fn info(&self, obj: &Json, spec: &EnvSpec) -> Result<Info, ProtocolError> {
        let Some((info, ip)) = self.member(obj, "", "info") else {
            if spec.info.is_empty() && spec.privileged.is_empty() {
                return Ok(Info::default());
            }
            return Err(self.err("info", "is missing (the spec declares info scalars or a privileged state)"));
        };
        let info = self.object(info, &ip)?;
        let scalars = match self.member(info, &ip, "scalars") {
            Some((v, p)) => self.f64s(v, &p, spec.info.len(), &format!("the spec's info names: {}", names_or_none(&spec.info)))?,
            None if spec.info.is_empty() => vec![],
            None => return Err(self.err("info.scalars", format!("is missing (the spec names {})", spec.info.join(", ")))),
        };
        let pd = spec.privileged_dim();
        let privileged = match self.member(info, &ip, "privileged") {
            Some((v, p)) => self.f32s(v, &p, pd, "the spec's privileged layout")?,
            None if pd == 0 => vec![],
            None => return Err(self.err("info.privileged", format!("is missing (the spec declares {pd} privileged values)"))),
        };
        Ok(Info { scalars, privileged })
    }
}

fn names_or_none(names: &[String]) -> String {
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

/// Parses a frame body into its envelope. `context` names the message in
/// errors (e.g. `step reply`).
pub fn parse_envelope(body: &str, context: &str) -> Result<Envelope, ProtocolError> {
    let r = Reader { context };
    let v = Json::parse(body).map_err(|e| r.err("", e))?;
    let v = match v {
        Json::Obj(_) => v,
        other => return Err(r.err("", format!("expected a JSON object, got {}", other.describe()))),
    };
    let (kind, kp) = r.required(&v, "", "type")?;
    let kind = r.str(kind, &kp)?.to_string();
    let id = match r.member(&v, "", "id") {
        Some((Json::Null, _)) | None => None,
        Some((x, p)) => Some(r.u64(x, &p)?),
    };
    Ok(Envelope { kind, id, body: v })
}

impl Envelope {
    /// The `message` of an `error` message.
    pub fn error_message(&self) -> String {
        match self.body.get("message") {
            Some(Json::Str(s)) => s.clone(),
            Some(other) => other.describe(),
            None => "(no message)".into(),
        }
    }
}

/// Reads the `protocol` of a hello and then, if it is ours, its spec.
/// Returns `Err(Ok(version))` for a version other than ours.
pub fn parse_hello(env: &Envelope) -> Result<Result<Hello, u64>, ProtocolError> {
    let r = Reader { context: "hello" };
    if env.kind != "hello" {
        return Err(r.err("type", format!("expected \"hello\" (the driver's first message), got \"{}\"", env.kind)));
    }
    let v = &env.body;
    let (p, pp) = r.required(v, "", "protocol")?;
    let protocol = r.u64(p, &pp)?;
    if protocol != PROTOCOL_VERSION as u64 {
        return Ok(Err(protocol));
    }
    let (s, sp) = r.required(v, "", "spec")?;
    let s = r.object(s, &sp)?;
    let get = |key: &str| r.required(s, &sp, key);
    let (name, np) = get("name")?;
    let (obs, op) = get("obs")?;
    let (ad, adp) = get("action_dim")?;
    let action_dim = r.u32(ad, &adp)? as usize;
    let (lo, lop) = get("action_low")?;
    let (hi, hip) = get("action_high")?;
    let (mes, mesp) = get("max_episode_steps")?;
    let (cp, cpp) = get("control_period_s")?;
    let info = match r.member(s, &sp, "info") {
        None => vec![],
        Some((v, p)) => {
            let a = r.array(v, &p)?;
            a.iter().enumerate().map(|(i, x)| r.str(x, &format!("{p}[{i}]")).map(String::from)).collect::<Result<_, _>>()?
        }
    };
    let layout = |key: &str| match r.member(s, &sp, key) {
        None => Ok(vec![]),
        Some((v, p)) => r.layout(v, &p),
    };
    let spec = EnvSpec {
        name: r.str(name, &np)?.to_string(),
        obs: r.layout(obs, &op)?,
        action_dim,
        action_low: r.f32s(lo, &lop, action_dim, "action_dim")?,
        action_high: r.f32s(hi, &hip, action_dim, "action_dim")?,
        max_episode_steps: r.u32(mes, &mesp)?,
        control_period_s: r.f64(cp, &cpp)?,
        info,
        privileged: layout("privileged")?,
        init_state: layout("init_state")?,
    };
    spec.validate().map_err(|e| r.err("spec", e.to_string()))?;
    let driver = match r.member(v, "", "driver") {
        None | Some((Json::Null, _)) => None,
        Some((d, p)) => Some(r.str(d, &p)?.to_string()),
    };
    Ok(Ok(Hello { protocol, spec, driver }))
}

/// Parses the body of a `reset` reply against `spec`.
pub fn parse_reset(env: &Envelope, spec: &EnvSpec) -> Result<ResetReply, ProtocolError> {
    let r = Reader { context: "reset reply" };
    let v = &env.body;
    let (obs, op) = r.required(v, "", "obs")?;
    let obs = r.f32s(obs, &op, spec.obs_dim(), "the spec's obs_dim")?;
    let info = r.info(v, spec)?;
    let state = match r.member(v, "", "state") {
        None | Some((Json::Null, _)) => None,
        Some((s, p)) => Some(r.f64s(s, &p, spec.init_state_dim(), "the spec's init_state layout")?),
    };
    Ok(ResetReply { obs, info, state })
}

/// Parses the body of a `step` reply against `spec`.
pub fn parse_step(env: &Envelope, spec: &EnvSpec) -> Result<StepReply, ProtocolError> {
    let r = Reader { context: "step reply" };
    let v = &env.body;
    let (obs, op) = r.required(v, "", "obs")?;
    let obs = r.f32s(obs, &op, spec.obs_dim(), "the spec's obs_dim")?;
    let (rw, rp) = r.required(v, "", "reward")?;
    let reward = r.f32(rw, &rp)?;
    let (t, tp) = r.required(v, "", "terminated")?;
    let terminated = r.bool(t, &tp)?;
    let (tr, trp) = r.required(v, "", "truncated")?;
    let truncated = r.bool(tr, &trp)?;
    let info = r.info(v, spec)?;
    Ok(StepReply { obs, reward, terminated, truncated, info })
}

/// An error for a reply of the wrong type or id.
pub fn unexpected(context: &str, field: &str, problem: String) -> ProtocolError {
    ProtocolError { context: context.into(), field: field.into(), problem }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> EnvSpec {
        crate::pendulum::spec(crate::pendulum::Variant::Partial)
    }

    fn hello_json(spec_json: &str) -> String {
        format!("{{\"type\":\"hello\",\"protocol\":1,\"driver\":\"t\",\"spec\":{spec_json}}}")
    }

    const PENDULUM_P: &str = r#"{"name":"pendulum-p","obs":[{"name":"cos_theta","size":1,"low":-1.0,"high":1.0},
        {"name":"sin_theta","size":1,"low":-1,"high":1}],"action_dim":1,"action_low":[-2.0],"action_high":[2.0],
        "max_episode_steps":200,"control_period_s":0.05,"info":["torque"],
        "privileged":[{"name":"theta","size":1,"low":-3.1415927410125732,"high":3.1415927410125732},
                      {"name":"theta_dot","size":1,"low":-8.0,"high":8.0}],
        "init_state":[{"name":"theta","size":1,"low":-100.0,"high":100.0},{"name":"theta_dot","size":1,"low":-8.0,"high":8.0}]}"#;

    fn hello(body: &str) -> Result<Result<Hello, u64>, ProtocolError> {
        parse_hello(&parse_envelope(body, "hello")?)
    }

    #[test]
    fn frames_round_trip_and_bad_frames_are_named() {
        let mut buf = Vec::new();
        write_frame(&mut buf, "{\"type\":\"close\"}").unwrap();
        write_frame(&mut buf, "é").unwrap();
        assert_eq!(&buf[..4], &16u32.to_le_bytes());
        let mut r = &buf[..];
        assert_eq!(read_frame(&mut r).unwrap().as_deref(), Some("{\"type\":\"close\"}"));
        assert_eq!(read_frame(&mut r).unwrap().as_deref(), Some("é"));
        assert_eq!(read_frame(&mut r).unwrap(), None, "clean end of stream");
        assert_eq!(read_frame(&mut &[5u8, 0][..]), Err(FrameError::Truncated { part: "length prefix", expected: 4, got: 2 }));
        assert_eq!(read_frame(&mut &[5u8, 0, 0, 0, b'a'][..]), Err(FrameError::Truncated { part: "body", expected: 5, got: 1 }));
        assert_eq!(read_frame(&mut &b"hell"[..]), Err(FrameError::Length(u32::from_le_bytes(*b"hell"))));
        assert_eq!(read_frame(&mut &[0u8, 0, 0, 0][..]), Err(FrameError::Length(0)));
        assert_eq!(read_frame(&mut &[2u8, 0, 0, 0, 0xff, 0xfe][..]), Err(FrameError::NotUtf8(0)));
        assert!(FrameError::Length(1819043176).to_string().contains("printed to stdout"));
    }

    #[test]
    fn requests_are_exact_json() {
        assert_eq!(reset_request(3, u64::MAX, None), "{\"type\":\"reset\",\"id\":3,\"seed\":18446744073709551615}");
        assert_eq!(reset_request(4, 1, Some(&[0.1, -2.0])), "{\"type\":\"reset\",\"id\":4,\"seed\":1,\"state\":[0.1,-2.0]}");
        assert_eq!(step_request(5, &[0.1f32, 2.0]), "{\"type\":\"step\",\"id\":5,\"action\":[0.10000000149011612,2.0]}");
        assert_eq!(safe_stop_request("no \"snapshot\""), "{\"type\":\"safe_stop\",\"reason\":\"no \\\"snapshot\\\"\"}");
        for body in [reset_request(1, 2, Some(&[1e-300])), step_request(1, &[f32::MAX]), safe_stop_request("x\ny"), close_request()] {
            Json::parse(&body).unwrap();
        }
    }

    #[test]
    fn hello_carries_the_full_spec() {
        let h = hello(&hello_json(PENDULUM_P)).unwrap().unwrap();
        assert_eq!(h.spec, spec());
        assert_eq!(h.driver.as_deref(), Some("t"));
        // null bounds are unbounded
        let s = PENDULUM_P.replace("\"low\":-1.0,\"high\":1.0", "\"low\":null,\"high\":null");
        let h = hello(&hello_json(&s)).unwrap().unwrap();
        assert_eq!((h.spec.obs[0].low, h.spec.obs[0].high), (f32::NEG_INFINITY, f32::INFINITY));
    }

    #[test]
    fn hello_errors_name_the_field() {
        let bad_version = "{\"type\":\"hello\",\"protocol\":7,\"spec\":\"whatever\"}";
        assert_eq!(hello(bad_version).unwrap(), Err(7), "the version is read before the spec");
        let cases = [
            (PENDULUM_P.replace("\"action_dim\":1", "\"action_dim\":-1"), "hello: field \"spec.action_dim\": expected a non-negative integer, got -1"),
            (PENDULUM_P.replace("\"size\":1,\"low\":-1,", "\"size\":1,\"low\":\"lo\","), "hello: field \"spec.obs[1].low\": expected a number, got \"lo\" (or null for unbounded)"),
            (PENDULUM_P.replace("\"action_high\":[2.0]", "\"action_high\":[2.0,3.0]"), "hello: field \"spec.action_high\": expected 1 numbers (action_dim), got 2"),
            (PENDULUM_P.replace("\"control_period_s\":0.05", "\"control_period_s\":0"), "hello: field \"spec\": spec 'pendulum-p' is inconsistent: control_period_s is 0"),
            (PENDULUM_P.replace("\"name\":\"pendulum-p\",", ""), "hello: field \"spec.name\": is missing"),
        ];
        for (s, want) in cases {
            assert_eq!(hello(&hello_json(&s)).unwrap_err().to_string(), want);
        }
        let e = hello("{\"type\":\"reset\"}").unwrap_err().to_string();
        assert!(e.contains("expected \"hello\""), "{e}");
        let e = parse_envelope("[1]", "hello").unwrap_err().to_string();
        assert_eq!(e, "hello: expected a JSON object, got an array of 1 elements");
    }

    fn step(body: &str) -> Result<StepReply, ProtocolError> {
        parse_step(&parse_envelope(body, "step reply")?, &spec())
    }

    #[test]
    fn step_replies_parse_and_errors_name_the_field() {
        let ok = r#"{"type":"step","id":2,"obs":[1.0,0.0],"reward":-0.5,"terminated":false,"truncated":false,"info":{"scalars":[0.25],"privileged":[0.0,1.0]}}"#;
        let s = step(ok).unwrap();
        assert_eq!((s.obs, s.reward, s.info.scalars, s.info.privileged), (vec![1.0, 0.0], -0.5, vec![0.25], vec![0.0, 1.0]));
        assert_eq!(parse_envelope(ok, "x").unwrap().id, Some(2));
        let cases = [
            (ok.replace("-0.5", "\"abc\""), "step reply: field \"reward\": expected a number, got \"abc\""),
            (ok.replace("[1.0,0.0]", "[1.0]"), "step reply: field \"obs\": expected 2 numbers (the spec's obs_dim), got 1"),
            (ok.replace("[1.0,0.0]", "[1.0,null]"), "step reply: field \"obs[1]\": expected a number, got null"),
            (ok.replace("[1.0,0.0]", "[1.0,1e39]"), "step reply: field \"obs[1]\": 1e39 does not fit in a 32-bit float"),
            (ok.replace("\"terminated\":false", "\"terminated\":0"), "step reply: field \"terminated\": expected true or false, got 0"),
            (ok.replace(",\"truncated\":false", ""), "step reply: field \"truncated\": is missing"),
            (ok.replace("[0.25]", "[]"), "step reply: field \"info.scalars\": expected 1 numbers (the spec's info names: torque), got 0"),
            (ok.replace(",\"privileged\":[0.0,1.0]", ""), "step reply: field \"info.privileged\": is missing (the spec declares 2 privileged values)"),
            (ok.replace("\"id\":2", "\"id\":\"2\""), "step reply: field \"id\": expected a non-negative integer, got \"2\""),
            ("{\"type\":\"step\",\"obs\":[1.0,0.0],\"reward\":NaN}".to_string(), "step reply: invalid JSON at byte 40: NaN and Infinity are not JSON (a Python driver should use json.dumps(..., allow_nan=False) and never send non-finite values)"),
        ];
        for (body, want) in cases {
            assert_eq!(step(&body).unwrap_err().to_string(), want);
        }
    }

    #[test]
    fn reset_replies_parse_with_optional_state() {
        let e = parse_envelope(r#"{"type":"reset","id":1,"obs":[1,0],"info":{"scalars":[0],"privileged":[0,0]},"state":[0.5,-1]}"#, "r").unwrap();
        let r = parse_reset(&e, &spec()).unwrap();
        assert_eq!(r.state, Some(vec![0.5, -1.0]));
        let e = parse_envelope(r#"{"type":"reset","id":1,"obs":[1,0],"info":{"scalars":[0],"privileged":[0,0]},"state":[0.5]}"#, "r").unwrap();
        assert_eq!(
            parse_reset(&e, &spec()).unwrap_err().to_string(),
            "reset reply: field \"state\": expected 2 numbers (the spec's init_state layout), got 1"
        );
    }
}
