//! The two balls of the paper's experiments.

/// Which ball is tossed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Ball {
    /// A small, light foam ball.
    Light,
    /// A tennis ball (ITF: 0.0335 m radius, 0.058 kg).
    Tennis,
}

impl Ball {
    /// Both balls, in table order.
    pub const ALL: [Ball; 2] = [Ball::Light, Ball::Tennis];

    /// Radius in metres.
    pub fn radius(self) -> f64 {
        match self {
            Ball::Light => 0.025,
            Ball::Tennis => 0.0335,
        }
    }

    /// Mass in kilograms.
    pub fn mass(self) -> f64 {
        match self {
            Ball::Light => 0.010,
            Ball::Tennis => 0.058,
        }
    }

    /// Lower-case name for files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Ball::Light => "light",
            Ball::Tennis => "tennis",
        }
    }
}
