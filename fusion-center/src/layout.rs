//! Where each state lives in the augmented state vector.
//!
//! `[p(3), v(3), a(3)] [k_d]? then per camera [δroll, δpitch, δyaw, (b_roll, b_pitch)?]`.
//! Per-camera blocks are appended when a camera first reports, so the filter is not fixed to
//! three cameras and adding one never moves an existing state.

/// Index of the first position state.
pub const POS: usize = 0;
/// Index of the first velocity state.
pub const VEL: usize = 3;
/// Index of the first acceleration state.
pub const ACC: usize = 6;
/// Number of target motion states.
pub const TARGET_DIM: usize = 9;

/// Layout of the augmented state.
#[derive(Debug, Clone, PartialEq)]
pub struct StateLayout {
    drag: bool,
    bias: bool,
    n_cameras: usize,
}

impl StateLayout {
    /// A layout without cameras yet.
    pub fn new(drag: bool, bias: bool) -> Self {
        Self {
            drag,
            bias,
            n_cameras: 0,
        }
    }
    /// Total state dimension.
    pub fn dim(&self) -> usize {
        self.camera_base() + self.n_cameras * self.camera_block_dim()
    }
    /// Number of camera blocks.
    pub fn n_cameras(&self) -> usize {
        self.n_cameras
    }
    /// Adds a camera block and returns its index.
    pub fn push_camera(&mut self) -> usize {
        self.n_cameras += 1;
        self.n_cameras - 1
    }
    /// Index of the drag coefficient, if estimated.
    pub fn drag(&self) -> Option<usize> {
        self.drag.then_some(TARGET_DIM)
    }
    /// Whether tilt-bias states exist.
    pub fn has_bias(&self) -> bool {
        self.bias
    }
    /// States per camera block.
    pub fn camera_block_dim(&self) -> usize {
        3 + if self.bias { 2 } else { 0 }
    }
    fn camera_base(&self) -> usize {
        TARGET_DIM + usize::from(self.drag)
    }
    /// Index of camera `c`'s first attitude-error state (roll, pitch, yaw follow).
    pub fn attitude(&self, c: usize) -> usize {
        self.camera_base() + c * self.camera_block_dim()
    }
    /// Index of camera `c`'s roll bias (pitch bias follows), if estimated.
    pub fn bias(&self, c: usize) -> Option<usize> {
        self.bias.then(|| self.attitude(c) + 3)
    }
    /// The states camera `c`'s observation depends on, in the order of [`BlockState`]
    /// (target, attitude error, drag, biases).
    ///
    /// [`BlockState`]: crate::observe::BlockState
    pub fn block_indices(&self, c: usize) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..TARGET_DIM).collect();
        let att = self.attitude(c);
        idx.extend(att..att + 3);
        if let Some(d) = self.drag() {
            idx.push(d);
        }
        if let Some(b) = self.bias(c) {
            idx.extend([b, b + 1]);
        }
        idx
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_cameras_with_all_options_has_25_states() {
        let mut l = StateLayout::new(true, true);
        for _ in 0..3 {
            l.push_camera();
        }
        assert_eq!(l.dim(), 9 + 1 + 3 * 5);
        assert_eq!(l.attitude(2), 20);
        assert_eq!(l.bias(2), Some(23));
        assert_eq!(
            l.block_indices(1),
            vec![0, 1, 2, 3, 4, 5, 6, 7, 8, 15, 16, 17, 9, 18, 19]
        );
        let plain = StateLayout::new(false, false);
        assert_eq!(plain.dim(), 9);
        assert_eq!(plain.bias(0), None);
    }
}
