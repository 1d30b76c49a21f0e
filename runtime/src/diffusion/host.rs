//! The diffusion student inside the 1 kHz loop: the sampler's work spread over the ticks of a
//! policy period, its targets through the [`Controller`]'s interpolation and safety layer.

use super::sampler::{DiffusionSampler, SampleError, SamplerState};
use crate::{Command, Controller, Fault, Instant, LoadError, Observation};

/// A [`Controller`] driven by a [`DiffusionSampler`].
///
/// On each tick: a fresh observation (a new stamp) joins the sampler's history and, when no sample
/// is running, starts one; the running sample advances by its share of the modelled work,
/// `⌈work / (k − 1)⌉` for a policy period of `k` ticks ([`DiffusionSampler::advance_work`], so a
/// sample started on any tick ends within the period, one tick spare); a finished sample's first-action targets go to [`Controller::submit_targets`]; then the
/// controller ticks (observation checks, watchdog, interpolation, safety layer). An observation the
/// sampler refuses latches the matching [`Fault`]. The first targets reach the command one to two
/// periods after their observation (the sample's period, then the controller's next segment).
pub struct DiffusionHost<'b, 's, const N: usize, const MAX_W: usize> {
    controller: Controller<'b, N, MAX_W>,
    sampler: DiffusionSampler<'b, 's>,
    share: u64,
    last_stamp: Option<Instant>,
    episode_start: bool,
    samples: u64,
}

impl<'b, 's, const N: usize, const MAX_W: usize> DiffusionHost<'b, 's, N, MAX_W> {
    /// Attaches `sampler` to `controller` (whose blob, if any, is unloaded).
    ///
    /// # Errors
    /// [`LoadError::ActionWidth`] when the student's action width is not `N`, or the controller's
    /// limits are invalid.
    pub fn new(
        mut controller: Controller<'b, N, MAX_W>,
        sampler: DiffusionSampler<'b, 's>,
    ) -> Result<Self, LoadError> {
        let n_act = sampler.blob().dims().n_act;
        if n_act != N {
            return Err(LoadError::ActionWidth {
                expected: N,
                found: n_act,
            });
        }
        controller.use_external_policy()?;
        let k = controller.config().policy_period_ticks.max(2);
        let share = sampler.work_per_tick(k - 1);
        Ok(Self {
            controller,
            sampler,
            share,
            last_stamp: None,
            episode_start: true,
            samples: 0,
        })
    }

    /// The controller.
    #[must_use]
    pub fn controller(&self) -> &Controller<'b, N, MAX_W> {
        &self.controller
    }

    /// The controller, e.g. to start it or clear a fault.
    pub fn controller_mut(&mut self) -> &mut Controller<'b, N, MAX_W> {
        &mut self.controller
    }

    /// The sampler.
    #[must_use]
    pub fn sampler(&self) -> &DiffusionSampler<'b, 's> {
        &self.sampler
    }

    /// Modelled sampler work per tick ([`DiffusionSampler::work_per_tick`]).
    #[must_use]
    pub fn share(&self) -> u64 {
        self.share
    }

    /// Samples finished so far.
    #[must_use]
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// The next observation starts a new episode: the history is refilled with it.
    pub fn new_episode(&mut self) {
        self.episode_start = true;
    }

    /// One tick at `now`. Never allocates, never panics; the command is always inside the limits.
    pub fn tick(&mut self, now: Instant, obs: &Observation<'_>) -> Command<N> {
        let fresh = self.last_stamp != Some(obs.stamp) && obs.stamp <= now;
        if fresh && self.controller.fault().is_none() {
            self.last_stamp = Some(obs.stamp);
            match self
                .sampler
                .push_observation(obs.values, self.episode_start)
            {
                Ok(()) => {
                    self.episode_start = false;
                    if self.sampler.state() != SamplerState::Running {
                        // Cannot fail: an observation was pushed.
                        let _ = self.sampler.begin();
                    }
                }
                Err(e) => self.controller.report_fault(match e {
                    SampleError::ObservationShape => Fault::ObservationShape,
                    SampleError::NonFiniteObservation => Fault::NonFiniteObservation,
                    _ => Fault::ObservationOutOfRange,
                }),
            }
        }
        if self.sampler.state() == SamplerState::Running
            && self.sampler.advance_work(self.share) == SamplerState::Done
        {
            let mut t = [0.0f32; N];
            if self.sampler.targets(&mut t) == Ok(true) {
                self.controller.submit_targets(&t);
                self.samples += 1;
            }
        }
        self.controller.tick(now, obs)
    }
}
