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

    /// Coefficient of restitution against a hard surface (tennis: ITF rebound of 135-147 cm
    /// from 254 cm gives about 0.75; a foam ball barely bounces).
    pub fn restitution(self) -> f64 {
        match self {
            Ball::Light => 0.3,
            Ball::Tennis => 0.75,
        }
    }

    /// Coulomb friction coefficient of the ball's surface (felt / foam on skin or wood).
    pub fn friction(self) -> f64 {
        match self {
            Ball::Light => 0.8,
            Ball::Tennis => 0.6,
        }
    }

    /// Linear damping rate standing in for air drag, 1/s: the quadratic drag
    /// 0.5 rho C_d A v^2 (rho 1.2 kg/m^3, C_d 0.5) divided by m v at v = 2 m/s.
    pub fn air_damping(self) -> f64 {
        let area = std::f64::consts::PI * self.radius() * self.radius();
        0.5 * 1.2 * 0.5 * area * 2.0 / self.mass()
    }

    /// Lower-case name for files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Ball::Light => "light",
            Ball::Tennis => "tennis",
        }
    }
}
