//! What the multi-target tracker ([`crate::multi`]) needs of a [`Tracker`] beyond the
//! single-target step: starting a track from a birth found outside it, and taking the camera
//! states (attitude errors, tilt biases, drag) of another track.

use super::*;

impl Tracker {
    /// Starts the track from a birth `fix` at `obs`'s capture time (`obs` holds the birth's
    /// one detection): the camera is registered, and the detection is fused unless the fix
    /// already holds it. Replaces any track held.
    pub(crate) fn start_from_fix(
        &mut self,
        fix: &InitialFix,
        obs: &Observation,
    ) -> Result<StepReport, StepError> {
        obs.validate()?;
        let c = self.ensure_camera(&obs.camera)?;
        self.note_pose(c, obs);
        self.cameras[c].counters.observations += 1;
        self.start_track(fix);
        if fix.includes_new {
            self.cameras[c].last_valid = Some(obs.t_capture);
            self.cameras[c].counters.accepted += 1;
            return Ok(StepReport {
                camera: c,
                outcome: StepOutcome::Initialised,
                innovation: Vec::new(),
                components: Vec::new(),
                log_likelihood: None,
            });
        }
        self.predict_to(obs.t_capture);
        Ok(self.update(c, obs))
    }

    /// Takes `other`'s camera states: for every camera `other` knows, its attitude error and
    /// tilt bias (mean, covariance among all camera states, random-walk rate, moving flag),
    /// and the drag state. The cross-covariance with `other`'s target states is left out (it
    /// belongs to another target), so this track starts with what the site already knows of
    /// its cameras, as if the camera-state estimate were shared, without the correlation.
    pub(crate) fn take_camera_states(&mut self, other: &Tracker) -> Result<(), StepError> {
        // Pairs of (index in other, index in self) for every camera and drag state.
        let mut pairs: Vec<(usize, usize)> = Vec::new();
        for (k, slot) in other.cameras.iter().enumerate() {
            let c = self.ensure_camera(&slot.id)?;
            self.cameras[c].moving = slot.moving;
            self.cameras[c].last_pose = slot.last_pose;
            let (ao, asf) = (other.layout.attitude(k), self.layout.attitude(c));
            pairs.extend((0..3).map(|i| (ao + i, asf + i)));
            if let (Some(bo), Some(bs)) = (other.layout.bias(k), self.layout.bias(c)) {
                pairs.extend((0..2).map(|i| (bo + i, bs + i)));
            }
        }
        if let (Some(d_o), Some(d_s)) = (other.layout.drag(), self.layout.drag()) {
            pairs.push((d_o, d_s));
        }
        let own: Vec<usize> = pairs.iter().map(|p| p.1).collect();
        // Cross-covariance of the taken states with this track's target states is dropped too:
        // the taken estimate did not come from this track's data.
        for &i in &own {
            for j in 0..self.layout.dim() {
                if !own.contains(&j) {
                    self.p[(i, j)] = 0.0;
                    self.p[(j, i)] = 0.0;
                }
            }
        }
        for &(io, is) in &pairs {
            self.x[is] = other.x[io];
            self.rw_rate[is] = other.rw_rate[io];
            for &(jo, js) in &pairs {
                self.p[(is, js)] = other.p[(io, jo)];
            }
        }
        self.reset_bank();
        Ok(())
    }
}
