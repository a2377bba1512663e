//! What a fingertip's 6-axis force-torque sensor and its known shape give a
//! real robot (the paper's robot, Section V-C): the force on the fingertip
//! and where it acts, both in the fingertip's own frame. Here they come from
//! MuJoCo's contacts: every contact one of whose geoms belongs to the
//! fingertip body counts, its force (`mj_contactForce`, the normal and
//! friction components) rotated out of the contact frame.
//!
//! - `force`: the sum of the contact forces *on* the fingertip (N).
//! - `point`: the force-weighted mean of the contact positions (m), the
//!   point a wrench sensor with a known fingertip surface reports; zero
//!   when nothing touches the fingertip.

use super::Sim;

/// One fingertip's contact force and point, in its body frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FingertipContact {
    pub force: [f64; 3],
    pub point: [f64; 3],
    /// The contact force's norm (N): what a force limit is checked against.
    pub force_norm: f64,
}

/// A contact on a fingertip in world coordinates: the force on the
/// fingertip body and the contact position, with the other geom's id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldContact {
    pub own_geom: usize,
    pub other_geom: usize,
    pub force: [f64; 3],
    pub pos: [f64; 3],
}

/// Every contact that touches `body`, with the force on `body` in world
/// coordinates. MuJoCo's contact normal points from `geom1` to `geom2`, and
/// the force `mj_contactForce` returns in the contact frame acts on `geom2`
/// (on `geom1` with the opposite sign).
pub fn contacts_on(sim: &Sim, body: usize) -> Vec<WorldContact> {
    let bodies = sim.model().geom_bodyid();
    let mut out = Vec::new();
    for (i, c) in sim.contact().iter().enumerate() {
        let (g1, g2) = (c.geom1 as usize, c.geom2 as usize);
        let (own, other, sign) = if bodies[g2] as usize == body {
            (g2, g1, 1.0)
        } else if bodies[g1] as usize == body {
            (g1, g2, -1.0)
        } else {
            continue;
        };
        let f = sim.contact_force(i);
        // frame rows: the normal, then the two tangents (world coordinates).
        let mut world = [0.0; 3];
        for (k, w) in world.iter_mut().enumerate() {
            *w = sign * (c.frame[k] * f[0] + c.frame[3 + k] * f[1] + c.frame[6 + k] * f[2]);
        }
        out.push(WorldContact { own_geom: own, other_geom: other, force: world, pos: c.pos });
    }
    out
}

/// The fingertip sensor reading of `body` (its contact force and point in
/// the body's frame).
pub fn fingertip_contact(sim: &Sim, body: usize) -> FingertipContact {
    let contacts = contacts_on(sim, body);
    let (origin, r) = (sim.xpos()[body], sim.xmat()[body]);
    let mut force = [0.0; 3];
    let mut weighted = [0.0; 3];
    let mut weight = 0.0;
    for c in &contacts {
        let n = norm(&c.force);
        for k in 0..3 {
            force[k] += c.force[k];
            weighted[k] += n * c.pos[k];
        }
        weight += n;
    }
    let point = if weight > 0.0 {
        let mean = weighted.map(|w| w / weight);
        to_body(&r, &[mean[0] - origin[0], mean[1] - origin[1], mean[2] - origin[2]])
    } else {
        [0.0; 3]
    };
    FingertipContact { force: to_body(&r, &force), point, force_norm: norm(&force) }
}

/// `R^T v`: a world vector in the frame whose orientation matrix (row-major,
/// columns = the frame's axes in world coordinates) is `r`.
pub fn to_body(r: &[f64; 9], v: &[f64; 3]) -> [f64; 3] {
    [
        r[0] * v[0] + r[3] * v[1] + r[6] * v[2],
        r[1] * v[0] + r[4] * v[1] + r[7] * v[2],
        r[2] * v[0] + r[5] * v[1] + r[8] * v[2],
    ]
}

pub fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mujoco_rs::prelude::{MjModel, MjtObjBase};

    /// A 1 kg box resting on the floor, rotated 90 degrees about x: the
    /// floor holds it up with its weight, which in the box's frame points
    /// along its +y axis (its local y is world +z after the rotation).
    #[test]
    fn a_resting_box_feels_its_weight_in_its_own_frame() {
        let xml = r#"<mujoco><compiler angle="radian"/><option timestep="0.002"/>
          <worldbody><geom name="floor" type="plane" size="1 1 .1"/>
            <body name="box" pos="0 0 0.05" euler="1.5707963267948966 0 0"><freejoint/>
              <geom type="box" size="0.05 0.05 0.05" mass="1"/></body>
          </worldbody></mujoco>"#;
        let model = MjModel::from_xml_string(xml).unwrap();
        let body = model.name_to_id(MjtObjBase::mjOBJ_BODY, "box").unwrap();
        let mut sim = Sim::new(Box::new(model));
        for _ in 0..500 {
            sim.step();
        }
        sim.forward();
        let c = fingertip_contact(&sim, body);
        // World force +z (9.81 N); the box's local y axis points along world +z
        // after rotating by +90 degrees about x, so the force is +y locally.
        assert!((c.force_norm - 9.81).abs() < 0.05, "{c:?}");
        assert!((c.force[1] - 9.81).abs() < 0.05 && c.force[0].abs() < 0.05 && c.force[2].abs() < 0.05, "{c:?}");
        // The contacts lie on the bottom face: world z = 0, i.e. local y = -0.05.
        assert!((c.point[1] + 0.05).abs() < 2e-3, "{c:?}");
        let floor = contacts_on(&sim, 0);
        assert!(!floor.is_empty() && floor.iter().all(|w| w.force[2] < 0.0), "the floor is pushed down: {floor:?}");
    }
}
