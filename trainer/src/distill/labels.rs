//! What the student of a DAgger distillation (UniDexGrasp++ eq. 1) is asked to match: the
//! teacher's mean action as the env receives it (clipped to the action box), or as the teacher's
//! actor outputs it.

use serde::{Deserialize, Serialize};

/// The action label of one visited state, from the teacher's mean action `μ_T`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DistillLabels {
    /// `clip(μ_T, −1, 1)`: what the env executes of the teacher's mean (the action box is
    /// `[−1, 1]` per channel). The student's mean is pulled onto the box's faces where the
    /// teacher saturates, and its exploration noise then moves the executed action off them on
    /// half its samples. The default (the project's behaviour before this choice existed).
    #[default]
    Clamped,
    /// `μ_T` as the teacher's actor outputs it, past ±1 where the teacher saturates: the student
    /// learns to saturate as far, so the env's clipping hides its noise there as it hides the
    /// teacher's. Under the mean action both label kinds execute the same action wherever the
    /// student matches its label. Not in the paper (eq. 1 writes `‖μ_S − μ_T‖²` without a clip).
    Raw,
}

impl DistillLabels {
    /// True for [`DistillLabels::Clamped`] (the default, left out of a written config so that runs
    /// started before this field existed keep their config identity).
    pub fn is_clamped(&self) -> bool {
        *self == DistillLabels::Clamped
    }

    /// Writes the label of the teacher mean `mean` into `out` (both one action wide).
    pub fn label_into(self, mean: &[f32], out: &mut [f32]) {
        for (o, &m) in out.iter_mut().zip(mean) {
            *o = match self {
                DistillLabels::Clamped => m.clamp(-1.0, 1.0),
                DistillLabels::Raw => m,
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clamped_labels_stop_at_the_action_box_and_raw_ones_do_not() {
        let mean = [-3.5, -1.0, -0.25, 0.0, 0.75, 1.0, 2.0];
        let mut out = [9.0; 7];
        DistillLabels::Clamped.label_into(&mean, &mut out);
        assert_eq!(out, [-1.0, -1.0, -0.25, 0.0, 0.75, 1.0, 1.0]);
        DistillLabels::Raw.label_into(&mean, &mut out);
        assert_eq!(out, mean);
        assert!(DistillLabels::default().is_clamped());
        assert!(!DistillLabels::Raw.is_clamped());
    }
}
