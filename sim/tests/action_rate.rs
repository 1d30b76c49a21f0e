//! The action-rate penalty (`[env.reward] w_action_rate`): paid on the change of the clipped action
//! from the previous step (the first step against the reset action), folded into the total, and
//! nothing else changes: the same actions give the same states and the same other terms with it
//! on or off.
mod common;

use unidex_sim::observation::ACTION_DIM;
use unidex_sim::task::Task;
use unidex_sim::{EnvConfig, GraspEnv};

/// Every step's reward terms and state hash for `actions`, with the penalty weight `w`.
fn run(w: f32, actions: &[[f32; ACTION_DIM]]) -> Vec<(unidex_sim::reward::RewardTerms, [u8; 32])> {
    let mut cfg = EnvConfig::default();
    cfg.reward.w_action_rate = w;
    let mut env = GraspEnv::new(cfg, common::model());
    env.reset(Task::new(0, [0.0, 0.0, 0.0, 1.0]), &common::cube(0.03));
    actions
        .iter()
        .map(|a| {
            let (r, _) = env.step(a).unwrap();
            (r.reward, env.state_hash())
        })
        .collect()
}

#[test]
fn the_penalty_is_the_squared_change_of_the_clipped_action_and_changes_nothing_else() {
    let mut env = GraspEnv::new(EnvConfig::default(), common::model());
    env.reset(Task::new(0, [0.0, 0.0, 0.0, 1.0]), &common::cube(0.03));
    let reset_action = env.last_action();
    let mut a1 = [0.0f32; ACTION_DIM];
    a1[2] = 1.0;
    a1[8] = 0.5;
    let mut a2 = a1;
    a2[2] = -3.0; // clipped to −1: a change of 2, not 4
    a2[8] = 0.25;
    let actions = [a1, a2, a2];
    let w = 0.01;
    let on = run(w, &actions);
    let off = run(0.0, &actions);
    let first: f32 = a1
        .iter()
        .zip(&reset_action)
        .map(|(x, y)| (x.clamp(-1.0, 1.0) - y) * (x.clamp(-1.0, 1.0) - y))
        .sum();
    let expect = [-w * first, -w * (4.0 + 0.0625), 0.0];
    for (k, ((r_on, h_on), (r_off, h_off))) in on.iter().zip(&off).enumerate() {
        assert_eq!(h_on, h_off, "step {k}: the penalty changed the state");
        assert_eq!(r_off.action_rate, 0.0);
        assert_eq!(
            (r_on.reach, r_on.lift, r_on.moving),
            (r_off.reach, r_off.lift, r_off.moving)
        );
        assert!(
            (r_on.action_rate - expect[k]).abs() < 1e-6,
            "step {k}: {} vs {}",
            r_on.action_rate,
            expect[k]
        );
        assert!((r_on.total - (r_off.total + r_on.action_rate)).abs() < 1e-6);
    }
}
