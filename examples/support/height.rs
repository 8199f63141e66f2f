//! `SCENE@dy`, shared by the `solver_defaults` and `newton_trace` examples: a scene named with
//! every node raised by `dy` metres — the same scene dropped from another height. A cloth
//! dropped onto a collider is chaotic (1 mm of height moves its iterations per step by
//! 10–20 %), so solver variants are compared over such ensembles, and a step of one member is
//! traced by the same name.
#![allow(dead_code)]

use optistep::scene::Scene;

/// `name@dy` split into the name and `dy` (0 without `@`).
pub fn split(spec: &str) -> Result<(&str, f64), String> {
    match spec.split_once('@') {
        Some((name, dy)) => dy
            .parse::<f64>()
            .map(|dy| (name, dy))
            .map_err(|e| format!("`{spec}`: the height after @: {e}")),
        None => Ok((spec, 0.0)),
    }
}

/// Every node of `scene` raised by `dy` metres (positions are `[x, y, z]` per node, `y` up).
pub fn raise(scene: &mut Scene, dy: f64) {
    for y in scene.system.positions.iter_mut().skip(1).step_by(3) {
        *y += dy;
    }
}
