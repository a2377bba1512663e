//! The transport's error: what failed, with the service it concerns.

/// What failed in the transport, with the service it concerns.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("run id `{0}` is not 1-64 chars of [A-Za-z0-9_.-]")]
    RunId(String),
    #[error("run `{run_id}` already has a live {role} (pid {holder}): one process per role and run (stop it, or give this one another run id)")]
    RoleTaken { run_id: String, role: String, holder: String },
    #[error("{what} is in use by a live process (pid {holder}; lock {path}): one writer at a time")]
    Held { what: String, path: String, holder: String },
    #[error("cannot take the lock {path}: {msg}")]
    RoleLock { path: String, msg: String },
    #[error("cannot create iceoryx2 node `{name}`: {msg}")]
    Node { name: String, msg: String },
    #[error("cannot open service `{service}`: {msg} (do all processes of the run use the same config?)")]
    Service { service: String, msg: String },
    #[error("cannot create a port on `{service}`: {msg} (too many processes for the config's sizes?)")]
    Port { service: String, msg: String },
    #[error("send on `{service}` failed: {msg}")]
    Send { service: String, msg: String },
    #[error("replay stalled: `{service}` buffer full for {waited_ms} ms; the frame was not delivered")]
    Stalled { service: String, waited_ms: u64 },
    #[error("receive on `{service}` failed: {msg}")]
    Receive { service: String, msg: String },
    #[error("wait on `{service}` failed: {msg}")]
    Wait { service: String, msg: String },
    #[error("snapshot v{version} not published: param[{index}] is not finite ({value})")]
    NonFiniteParams { version: u64, index: usize, value: f32 },
    #[error("actor id {actor} out of range: the config allows ids below {max} (env.actors + transport.spare_publishers)")]
    ActorId { actor: u32, max: usize },
    #[error("replay acknowledged {acked} of {sent} frames of this actor within the timeout ({queued} transitions still queued, unsent)")]
    Unacknowledged { sent: u64, acked: u64, queued: usize },
    #[error("transition has obs {obs} + action {act} + state {state} floats, sender was sized for {max}")]
    TooLarge { obs: usize, act: usize, state: usize, max: usize },
    #[error("the frame being packed holds its maximum of {max} transitions; send it first")]
    PackFull { max: usize },
    #[error("a frame packs transitions of one shape: obs {} + action {} + state {} does not match the queued obs {} + action {} + state {}", got.0, got.1, got.2, want.0, want.1, want.2)]
    MixedDims { got: (usize, usize, usize), want: (usize, usize, usize) },
}
