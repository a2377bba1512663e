//! Entry point of the fuzz target for the hardware-driver protocol (see
//! `proto::fuzz`): arbitrary bytes as what a driver writes to its stdout.

use super::protocol;

/// The bytes as a driver's output stream: length-prefixed frames, each a
/// JSON message read as a hello, a reset reply and a step reply of the
/// pendulum-p spec.
pub fn driver(data: &[u8]) {
    let spec = crate::pendulum::spec(crate::pendulum::Variant::Partial);
    let mut r = data;
    // Each frame consumes its prefix at least, so this ends.
    while let Ok(Some(body)) = protocol::read_frame(&mut r) {
        let Ok(env) = protocol::parse_envelope(&body, "fuzz") else { continue };
        let _ = protocol::parse_hello(&env);
        let _ = protocol::parse_reset(&env, &spec);
        let _ = protocol::parse_step(&env, &spec);
        let _ = env.error_message();
    }
}
