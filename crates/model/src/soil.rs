//! The layered soil profile and its exact piecewise integrals (MODEL.md section 2).

use std::f64::consts::PI;

use super::config::Soil;

/// Bearing factors of one layer for a given blade angle (eqs. 14 and 22).
/// They depend only on φ, γ, η, δ and b, so they are computed once per layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BearingFactors {
    pub n_q: f64,
    pub n_c: f64,
    pub n_gamma: f64,
    /// `k1` of eq. 14 (1/m·kN/m³ so that `k1·p²` is a pressure).
    pub k1: f64,
}

impl BearingFactors {
    /// `φ`, `η`, `δ` in radians; `gamma` in kN/m³; `b` in m.
    pub fn new(phi: f64, eta: f64, delta: f64, gamma: f64, b: f64) -> Self {
        let (sp, tp) = (phi.sin(), phi.tan());
        let e = (PI * tp).exp();
        let n_q = (1.0 + sp) * e / (1.0 - sp * (2.0 * eta + phi).sin());
        let n_c = if phi.abs() < 1e-9 {
            // φ → 0: (N_q − 1)·cot φ → 1 + π + sin 2η
            1.0 + PI + (2.0 * eta).sin()
        } else {
            (n_q - 1.0) / tp
        };
        let n_gamma = (n_q - 1.0) * (1.4 * phi).tan();
        let k0 = 0.95 - sp;
        let k1 = k0 * gamma * delta.tan() * e / (b * (PI / 4.0 + phi / 2.0).tan());
        Self {
            n_q,
            n_c,
            n_gamma,
            k1,
        }
    }
}

/// One layer, compiled: properties plus the cumulative integrals at its top.
#[derive(Debug, Clone, PartialEq)]
pub struct SoilLayer {
    pub top: f64,
    /// `f64::INFINITY` for the last layer.
    pub bottom: f64,
    pub gamma: f64,
    pub phi: f64,
    pub cohesion: f64,
    /// Skin friction, already multiplied by the friction factor.
    pub friction: f64,
    pub bearing: BearingFactors,
    /// `c·N_c + ½·γ·b·N_γ`: the part of the blade's unit resistance `q_i` (eq. 14)
    /// that does not depend on the plug.
    pub blade_base: f64,
    /// `∫_0^top γ`, `∫_0^top f`, `∫_0^top f·z`.
    cum_gamma: f64,
    cum_f: f64,
    cum_fz: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SoilProfile {
    pub layers: Vec<SoilLayer>,
    /// `z_r` (m).
    pub ramp: f64,
    /// `1/z_r`: the friction integrals multiply by it (division is the slow part
    /// of the solver's inner loop).
    per_ramp: f64,
}

impl SoilProfile {
    /// `soil` must be validated. `eta`, `b` are the blade's angle (rad) and width (m).
    pub fn new(soil: &Soil, eta: f64, b: f64, friction_factor: f64) -> Self {
        let delta = soil.wall_friction_angle_deg.to_radians();
        let mut layers: Vec<SoilLayer> = Vec::with_capacity(soil.layers.len());
        let (mut cg, mut cf, mut cfz) = (0.0, 0.0, 0.0);
        for l in &soil.layers {
            let phi = l.friction_angle_deg.to_radians();
            let bottom = l.bottom_m.unwrap_or(f64::INFINITY);
            let friction = l.skin_friction_kpa * friction_factor;
            let bearing = BearingFactors::new(phi, eta, delta, l.unit_weight_kn_m3, b);
            layers.push(SoilLayer {
                top: l.top_m,
                bottom,
                gamma: l.unit_weight_kn_m3,
                phi,
                cohesion: l.cohesion_kpa,
                friction,
                bearing,
                blade_base: l.cohesion_kpa * bearing.n_c
                    + 0.5 * l.unit_weight_kn_m3 * b * bearing.n_gamma,
                cum_gamma: cg,
                cum_f: cf,
                cum_fz: cfz,
            });
            if bottom.is_finite() {
                let t = bottom - l.top_m;
                cg += l.unit_weight_kn_m3 * t;
                cf += friction * t;
                cfz += friction * (bottom * bottom - l.top_m * l.top_m) / 2.0;
            }
        }
        Self {
            layers,
            ramp: soil.friction_ramp_depth_m,
            per_ramp: 1.0 / soil.friction_ramp_depth_m,
        }
    }

    /// Index of the layer at depth `z`: `top ≤ z < bottom`; the first layer also
    /// serves depths above ground (a tilted blade near the surface), the last every deeper one.
    #[inline]
    pub fn layer_index(&self, z: f64) -> usize {
        self.layer_index_from(z, 0)
    }

    /// [`SoilProfile::layer_index`], searched down from layer `i`, which must not be
    /// below the answer (the top of layer `i` at most `z`, or `i = 0`).
    #[inline]
    pub fn layer_index_from(&self, z: f64, mut i: usize) -> usize {
        // Few layers: a linear scan beats a binary search.
        while i + 1 < self.layers.len() && z >= self.layers[i].bottom {
            i += 1;
        }
        i
    }

    #[inline]
    pub fn layer_at(&self, z: f64) -> &SoilLayer {
        &self.layers[self.layer_index(z)]
    }

    /// The soil at depth `z`, with the cumulative integrals down to it.
    #[inline]
    pub fn point(&self, z: f64) -> SoilPoint {
        self.point_from(z, 0)
    }

    /// [`SoilProfile::point`], its layer searched down from layer `i` (as in
    /// [`SoilProfile::layer_index_from`]).
    #[inline]
    pub fn point_from(&self, z: f64, i: usize) -> SoilPoint {
        let layer = self.layer_index_from(z, i);
        let l = &self.layers[layer];
        let d = z - l.top;
        SoilPoint {
            z,
            layer,
            gamma: l.gamma,
            friction: l.friction,
            cum_gamma: l.cum_gamma + l.gamma * d,
            cum_f: l.cum_f + l.friction * d,
            cum_fz: l.cum_fz + l.friction * (z * z - l.top * l.top) / 2.0,
        }
    }

    /// Overburden `S(a, b) = ∫_a^b γ(z) dz`.
    #[inline]
    pub fn overburden(&self, a: f64, b: f64) -> f64 {
        self.point(b).cum_gamma - self.point(a).cum_gamma
    }

    /// Skin-friction integral `F(a, b)`; see [`SoilProfile::friction_between`].
    #[inline]
    pub fn friction(&self, a: f64, b: f64) -> (f64, f64, f64) {
        self.friction_between(&self.point(a), &self.point(b))
    }

    /// Skin-friction integral `F(a, b) = ∫_a^b f(z)·min((z − a)/z_r, 1) dz` for a
    /// contact starting at `a` (eqs. 12–13, layered), with its derivatives
    /// `(F, ∂F/∂a, ∂F/∂b)`. 0 when `b ≤ a`.
    #[inline]
    pub fn friction_between(&self, a: &SoilPoint, b: &SoilPoint) -> (f64, f64, f64) {
        if b.z <= a.z {
            return (0.0, 0.0, 0.0);
        }
        if self.ramp <= 0.0 {
            return (b.cum_f - a.cum_f, -a.friction, b.friction);
        }
        let c_z = a.z + self.ramp;
        let c = if c_z >= b.z {
            *b
        } else {
            self.point_from(c_z, a.layer)
        };
        let ramp_part = ((c.cum_fz - a.cum_fz) - a.z * (c.cum_f - a.cum_f)) * self.per_ramp;
        let value = ramp_part + (b.cum_f - c.cum_f);
        let d_a = -(c.cum_f - a.cum_f) * self.per_ramp;
        let d_b = b.friction * ((b.z - a.z) * self.per_ramp).min(1.0);
        (value, d_a, d_b)
    }
}

/// Soil properties at one depth and the integrals from the surface down to it:
/// computed once, shared by every integral that starts or ends there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SoilPoint {
    pub z: f64,
    /// The layer at `z`.
    pub layer: usize,
    pub gamma: f64,
    pub friction: f64,
    /// `∫_0^z γ`, `∫_0^z f`, `∫_0^z f·z`.
    cum_gamma: f64,
    cum_f: f64,
    cum_fz: f64,
}

impl SoilPoint {
    /// `S(a, b)` between two points.
    #[inline]
    pub fn overburden_to(&self, b: &SoilPoint) -> f64 {
        b.cum_gamma - self.cum_gamma
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Excavation, Layer};

    fn one_layer(f: f64, ramp: f64) -> SoilProfile {
        let soil = Soil {
            layers: vec![Layer {
                id: "1".into(),
                name: String::new(),
                top_m: 0.0,
                bottom_m: None,
                unit_weight_kn_m3: 18.0,
                friction_angle_deg: 20.0,
                cohesion_kpa: 10.0,
                skin_friction_kpa: f,
            }],
            wall_friction_angle_deg: 12.0,
            friction_ramp_depth_m: ramp,
            initial_inner_soil_depth_m: 0.0,
            outer_soil_depth_m: 0.0,
            excavation: Excavation::Drained,
            groundwater_depth_m: 0.0,
            water_unit_weight_kn_m3: 10.0,
        };
        SoilProfile::new(&soil, 55f64.to_radians(), 0.5, 1.0)
    }

    #[test]
    fn single_layer_friction_is_the_papers_eqs_12_and_13() {
        let p = one_layer(20.0, 5.0);
        // eq. 12, h ≤ 5 m: f·h²/10
        assert!((p.friction(0.0, 3.0).0 - 20.0 * 9.0 / 10.0).abs() < 1e-9);
        // eq. 13, h > 5 m: f·h − 2.5·f
        assert!((p.friction(0.0, 12.0).0 - (20.0 * 12.0 - 2.5 * 20.0)).abs() < 1e-9);
        // the contact may start below ground: only its length counts
        assert!((p.friction(4.0, 16.0).0 - (20.0 * 12.0 - 2.5 * 20.0)).abs() < 1e-9);
        assert_eq!(p.friction(5.0, 5.0).0, 0.0);
    }

    #[test]
    fn friction_derivatives_match_finite_differences() {
        let p = one_layer(20.0, 5.0);
        for (a, b) in [(0.0, 3.0), (1.0, 9.0), (2.5, 7.49)] {
            let (_, da, db) = p.friction(a, b);
            let h = 1e-6;
            let fda = (p.friction(a + h, b).0 - p.friction(a - h, b).0) / (2.0 * h);
            let fdb = (p.friction(a, b + h).0 - p.friction(a, b - h).0) / (2.0 * h);
            assert!((da - fda).abs() < 1e-5, "{da} vs {fda}");
            assert!((db - fdb).abs() < 1e-5, "{db} vs {fdb}");
        }
    }

    #[test]
    fn bearing_factors_for_phi_30_and_eta_55_are_hand_worked() {
        // φ = 30°, η = 55°: sin φ = 0.5, e^(π tan φ) = e^1.813799 = 6.133707,
        // sin(2η + φ) = sin 140° = 0.642788.
        // N_q = 1.5·6.133707 / (1 − 0.5·0.642788) = 9.200561 / 0.678606 = 13.558027
        // N_c = 12.558027 / tan 30° = 21.751141, N_γ = 12.558027·tan 42° = 11.307298
        let f = BearingFactors::new(30f64.to_radians(), 55f64.to_radians(), 0.0, 18.0, 0.5);
        assert!((f.n_q - 13.558027).abs() < 1e-5, "{}", f.n_q);
        assert!((f.n_c - 21.751141).abs() < 1e-5, "{}", f.n_c);
        assert!((f.n_gamma - 11.307298).abs() < 1e-5, "{}", f.n_gamma);
        // δ = 0: no wall friction, no k1
        assert_eq!(f.k1, 0.0);
    }

    #[test]
    fn n_c_is_continuous_at_phi_zero() {
        let eta = 55f64.to_radians();
        let at_zero = BearingFactors::new(0.0, eta, 0.2, 18.0, 0.5);
        let near = BearingFactors::new(1e-6, eta, 0.2, 18.0, 0.5);
        assert!((at_zero.n_c - (1.0 + PI + (2.0 * eta).sin())).abs() < 1e-12);
        assert!(
            (at_zero.n_c - near.n_c).abs() < 1e-4,
            "{} vs {}",
            at_zero.n_c,
            near.n_c
        );
        assert!((at_zero.n_q - 1.0).abs() < 1e-12);
        assert_eq!(at_zero.n_gamma, 0.0);
    }
}
