//! The privileged scripted grasp (`unidex_sim::scripted`) as a DAgger teacher: one script state per
//! env, reset with the env, labelling each step from the physics world it reads.

use unidex_sim::observation::{ACTION_DIM, OBS_DIM};
use unidex_sim::scripted::ScriptedGrasp;
use unidex_sim::VecEnv;

use crate::runner::Guide;

/// One [`ScriptedGrasp`] per env, all made from one template (its gains, posture and timing).
#[derive(Debug, Default)]
pub struct ScriptedGuide {
    /// The script every env starts from at its reset.
    pub template: ScriptedGrasp,
    grasps: Vec<ScriptedGrasp>,
}

impl ScriptedGuide {
    /// A guide whose envs all run copies of `template`.
    pub fn new(template: ScriptedGrasp) -> Self {
        ScriptedGuide {
            template,
            grasps: Vec::new(),
        }
    }
}

impl Guide for ScriptedGuide {
    fn reset(&mut self, envs: &VecEnv) {
        self.grasps = (0..envs.len())
            .map(|e| {
                let mut g = self.template;
                g.reset(envs.env(e));
                g
            })
            .collect();
    }

    fn label(&mut self, envs: &VecEnv, obs: &[f32], t: usize, actions: &mut [f32]) {
        for (e, g) in self.grasps.iter_mut().enumerate() {
            let o: &[f32; OBS_DIM] = obs[e * OBS_DIM..(e + 1) * OBS_DIM]
                .try_into()
                .expect("OBS_DIM values");
            actions[e * ACTION_DIM..(e + 1) * ACTION_DIM].copy_from_slice(&g.act(
                envs.env(e),
                o,
                t,
            ));
        }
    }
}
