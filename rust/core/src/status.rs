//! How a trajectory ends.
//!
//! A failing trajectory is not an error of the run: its [`Status`] is one entry of the results
//! and the rest of a sweep goes on. The `u8` values are what sweeps report per sample and the
//! names are what Python shows (`robustiol._core.STATUS_NAMES`, in [`Status::ALL`] order, so
//! that a code indexes its name).

/// How a trajectory ended. The numeric values are what the sweep reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Status {
    /// Reached the final time.
    Ok = 0,
    /// A state, an input or a state derivative became non-finite (a blow-up).
    Diverged = 1,
    /// The step size fell below the minimum step.
    StepUnderflow = 2,
    /// More attempted steps than `max_steps`.
    StepLimit = 3,
    /// The nominal characteristic matrix β_o(x) was singular.
    SingularBeta = 4,
    /// The run was cancelled before this trajectory finished (or started).
    Cancelled = 5,
    /// A state left the state box [x_min, x_max] of the closed loop.
    LeftBox = 6,
}

impl Status {
    /// Every status, in the order of their codes (`ALL[s as usize] == s`).
    pub const ALL: [Status; 7] = [
        Status::Ok,
        Status::Diverged,
        Status::StepUnderflow,
        Status::StepLimit,
        Status::SingularBeta,
        Status::Cancelled,
        Status::LeftBox,
    ];

    /// The name Python uses for this status.
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Diverged => "diverged",
            Status::StepUnderflow => "step_underflow",
            Status::StepLimit => "step_limit",
            Status::SingularBeta => "singular_beta",
            Status::Cancelled => "cancelled",
            Status::LeftBox => "left_box",
        }
    }

    /// One line on what the status means, for reports and the Python documentation.
    pub fn description(self) -> &'static str {
        match self {
            Status::Ok => "reached the final time",
            Status::Diverged => "a state, an input or a state derivative became non-finite (a blow-up)",
            Status::StepUnderflow => "the step size fell below the minimum step (min_step, or 10 ulp of t)",
            Status::StepLimit => "more attempted steps (accepted + rejected) than max_steps",
            Status::SingularBeta => "the nominal characteristic matrix β_o(x) was singular (paper eq. 21)",
            Status::Cancelled => "the run was cancelled before this trajectory finished (or started)",
            Status::LeftBox => "a state left the state box [x_min, x_max] of the closed loop",
        }
    }

    /// The status with code `code`, if there is one.
    pub fn from_u8(code: u8) -> Option<Status> {
        Status::ALL.get(code as usize).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_index_all_and_names_are_distinct() {
        for (i, s) in Status::ALL.iter().enumerate() {
            assert_eq!(*s as usize, i);
            assert_eq!(Status::from_u8(i as u8), Some(*s));
            assert!(!s.description().is_empty());
            assert_eq!(Status::ALL.iter().filter(|o| o.name() == s.name()).count(), 1);
        }
        assert_eq!(Status::from_u8(Status::ALL.len() as u8), None);
    }
}
