//! The caisson compiled for computation, and the forces on it at a state
//! (MODEL.md sections 1 and 3).

use std::f64::consts::PI;

use super::config::{Excavation, SiteConfig};
use super::soil::SoilProfile;

/// One chamber, compiled.
#[derive(Debug, Clone, PartialEq)]
pub struct ChamberGeom {
    pub id: String,
    /// `A_i` (m²).
    pub area: f64,
    /// `U_i` (m).
    pub blade: f64,
    pub x: f64,
    pub y: f64,
}

/// Position of the caisson: `h` (m) and the two tilts (rad).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    pub h: f64,
    pub theta_n: f64,
    pub theta_e: f64,
}

impl Pose {
    /// The pose of a state (tilts in degrees there, radians here).
    pub fn of(state: &super::request::State) -> Self {
        Self {
            h: state.depth_m,
            theta_n: state.tilt_ns_deg.to_radians(),
            theta_e: state.tilt_ew_deg.to_radians(),
        }
    }

    /// Local blade depth `h_i = h + y_i·θn + x_i·θe` (small angles).
    #[inline]
    pub fn local_depth(&self, c: &ChamberGeom) -> f64 {
        self.h + c.y * self.theta_n + c.x * self.theta_e
    }
}

/// A validated site, ready for the solver: layer factors precomputed, chambers flat.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    pub soil: SoilProfile,
    pub chambers: Vec<ChamberGeom>,
    /// `G` (kN).
    pub weight: f64,
    /// `m = G/g` (t).
    pub mass: f64,
    /// `I` (t·m²), below eq. 21.
    pub inertia: f64,
    /// `H` (m).
    pub height: f64,
    pub outer_diameter: f64,
    /// `U1` (m).
    pub outer_perimeter: f64,
    /// `z_out` (m).
    pub outer_soil_depth: f64,
    /// `e0` (m).
    pub initial_inner_soil_depth: f64,
    /// `γ_w·A_wall` (kN/m) and `z_w` (m) when excavation is undrained.
    pub buoyancy: Option<(f64, f64)>,
    pub blade_width: f64,
    /// `K_m·K_mp`, times the calibrated blade factor.
    pub blade_coefficient: f64,
    /// `λt`, `λr` (1/s).
    pub sinking_damping: f64,
    pub tilt_damping: f64,
}

/// Everything the solver needs at one state: forces, moments, and their
/// derivatives with respect to the pose and to time (through excavation).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Forces {
    /// `D = G − N_w` (kN).
    pub driving: f64,
    pub d_driving_dh: f64,
    /// `R_f`: outer-wall friction plus plug friction (kN).
    pub wall_friction: f64,
    /// `R_j = Σ R_ji` (kN).
    pub blade: f64,
    /// `Σ R_ji·y_i`, `Σ R_ji·x_i` (kN·m).
    pub moment_n: f64,
    pub moment_e: f64,
    /// `∂R/∂(h, θn, θe)`.
    pub dr: [f64; 3],
    /// `∂(Σ R_ji·y_i)/∂(h, θn, θe)`.
    pub dmn: [f64; 3],
    /// `∂(Σ R_ji·x_i)/∂(h, θn, θe)`.
    pub dme: [f64; 3],
    /// `∂R/∂t`, `∂(Σ R_ji·y_i)/∂t`, `∂(Σ R_ji·x_i)/∂t` from the digging rates.
    pub dr_dt: f64,
    pub dmn_dt: f64,
    pub dme_dt: f64,
}

impl Forces {
    /// Limit resistance `R = R_f + R_j`.
    pub fn resistance(&self) -> f64 {
        self.loads().resistance()
    }

    /// `D − R`: the caisson slides while this is positive.
    pub fn excess(&self) -> f64 {
        self.loads().excess()
    }

    /// Sinking coefficient `K_s = (G − N_w)/(R_f + R_j)`, eq. 29.
    pub fn sinking_coefficient(&self) -> f64 {
        self.loads().sinking_coefficient()
    }

    pub fn loads(&self) -> Loads {
        Loads {
            driving: self.driving,
            wall_friction: self.wall_friction,
            blade: self.blade,
            moment_n: self.moment_n,
            moment_e: self.moment_e,
        }
    }
}

/// The forces and moments of [`Forces`] without their derivatives: all that the
/// equations of motion, the breakaway test and `K_s` need, for less work.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Loads {
    /// `D = G − N_w` (kN).
    pub driving: f64,
    /// `R_f` (kN).
    pub wall_friction: f64,
    /// `R_j` (kN).
    pub blade: f64,
    /// `Σ R_ji·y_i`, `Σ R_ji·x_i` (kN·m).
    pub moment_n: f64,
    pub moment_e: f64,
}

impl Loads {
    /// Limit resistance `R = R_f + R_j`.
    pub fn resistance(&self) -> f64 {
        self.wall_friction + self.blade
    }

    /// `D − R`: the caisson slides while this is positive.
    pub fn excess(&self) -> f64 {
        self.driving - self.resistance()
    }

    /// Sinking coefficient `K_s = (G − N_w)/(R_f + R_j)`, eq. 29.
    pub fn sinking_coefficient(&self) -> f64 {
        self.driving / self.resistance()
    }
}

/// Resistance terms of one chamber at local blade depth `h_i` with soil surface `e_i`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChamberResistance {
    /// `R_ji` (kN).
    pub blade: f64,
    /// `U_i·F(e_i, e_i + p_i)` (kN).
    pub plug_friction: f64,
    pub d_blade_dh: f64,
    pub d_plug_dh: f64,
    pub d_blade_de: f64,
    pub d_plug_de: f64,
}

impl Model {
    /// `site` must have passed `validate_site`.
    pub fn new(site: &SiteConfig) -> Self {
        let c = &site.caisson;
        let k = &site.coefficients;
        let soil = SoilProfile::new(
            &site.soil,
            c.blade_angle_deg.to_radians(),
            c.blade_width_m,
            k.friction_factor,
        );
        let mass = c.weight_kn / k.gravity_m_s2;
        let (d1, d2, hh) = (c.outer_diameter_m, c.inner_diameter_m, c.height_m);
        let inertia = mass * (3.0 * (5.0 * d1 * d1 + d2 * d2) + 16.0 * hh * hh) / 48.0;
        let wall_area = c
            .wall_plan_area_m2
            .unwrap_or(PI * (d1 * d1 - d2 * d2) / 4.0);
        let buoyancy = (site.soil.excavation == Excavation::Undrained).then_some((
            site.soil.water_unit_weight_kn_m3 * wall_area,
            site.soil.groundwater_depth_m,
        ));
        Self {
            soil,
            chambers: site
                .chambers
                .iter()
                .map(|ch| ChamberGeom {
                    id: ch.id.clone(),
                    area: ch.plan_area_m2,
                    blade: ch.blade_length_m,
                    x: ch.x_m,
                    y: ch.y_m,
                })
                .collect(),
            weight: c.weight_kn,
            mass,
            inertia,
            height: hh,
            outer_diameter: d1,
            outer_perimeter: c.outer_perimeter_m.unwrap_or(PI * d1),
            outer_soil_depth: site.soil.outer_soil_depth_m,
            initial_inner_soil_depth: site.soil.initial_inner_soil_depth_m,
            buoyancy,
            blade_width: c.blade_width_m,
            blade_coefficient: k.k_m * k.k_mp * k.blade_factor,
            sinking_damping: k.sinking_damping_per_s,
            tilt_damping: k.tilt_damping_per_s,
        }
    }

    /// Soil surface depth in each chamber, `e_i = e0 + V_i/A_i`.
    pub fn soil_surfaces(&self, volumes: &[f64]) -> Vec<f64> {
        self.chambers
            .iter()
            .zip(volumes)
            .map(|(c, v)| self.initial_inner_soil_depth + v / c.area)
            .collect()
    }

    /// Total volume removed, back from the soil surfaces.
    pub fn total_volume(&self, surfaces: &[f64]) -> f64 {
        self.chambers
            .iter()
            .zip(surfaces)
            .map(|(c, e)| (e - self.initial_inner_soil_depth) * c.area)
            .sum()
    }

    /// Index of the soil layer at each chamber's blade.
    pub fn blade_layers(&self, pose: &Pose, out: &mut Vec<usize>) {
        out.clear();
        out.extend(
            self.chambers
                .iter()
                .map(|c| self.soil.layer_index(pose.local_depth(c))),
        );
    }

    /// Buoyancy `N_w` at centre depth `h` and its derivative (section 3).
    pub fn buoyancy(&self, h: f64) -> (f64, f64) {
        match self.buoyancy {
            Some((k, zw)) if h > zw => (k * (h - zw), k),
            _ => (0.0, 0.0),
        }
    }

    /// Blade resistance `R_ji` (eqs. 14, 22) and plug friction of one chamber, with
    /// their derivatives in `h_i` and `e_i`. `layer` is the layer whose φ, c, γ act
    /// on the blade (the one at `h_i`, held fixed by the solver within a step).
    // Always inlined: the solver's inner loop, where `loads` also sheds the
    // derivatives it does not use.
    #[inline(always)]
    pub fn chamber_resistance(
        &self,
        c: &ChamberGeom,
        h_i: f64,
        e_i: f64,
        layer: usize,
    ) -> ChamberResistance {
        if c.blade <= 0.0 {
            return ChamberResistance::default();
        }
        let l = &self.soil.layers[layer];
        let bf = &l.bearing;
        let scale = self.blade_coefficient * c.blade * self.blade_width;
        let p = h_i - e_i;
        if p <= 0.0 {
            // Dug below the blade: no plug, no surcharge, no plug friction.
            return ChamberResistance {
                blade: scale * l.blade_base,
                ..Default::default()
            };
        }
        // The blade is below the soil surface, and mostly still in `layer`.
        let top = self.soil.point(e_i);
        let from = if h_i >= l.top { layer } else { top.layer };
        let tip = self.soil.point_from(h_i, from);
        let surcharge = top.overburden_to(&tip) + bf.k1 * p * p;
        let (fr, dfa, dfb) = self.soil.friction_between(&top, &tip);
        ChamberResistance {
            blade: scale * (l.blade_base + bf.n_q * surcharge),
            plug_friction: c.blade * fr,
            d_blade_dh: scale * bf.n_q * (tip.gamma + 2.0 * bf.k1 * p),
            d_plug_dh: c.blade * dfb,
            d_blade_de: -scale * bf.n_q * (top.gamma + 2.0 * bf.k1 * p),
            d_plug_de: c.blade * dfa,
        }
    }

    /// Forces at `pose` with soil surfaces `e` digging down at `e_rate` (m/s), the
    /// blade of chamber `i` in layer `layers[i]`.
    pub fn forces(&self, pose: &Pose, e: &[f64], e_rate: &[f64], layers: &[usize]) -> Forces {
        let (nw, dnw) = self.buoyancy(pose.h);
        let (outer, _, d_outer) = self.soil.friction(self.outer_soil_depth, pose.h);
        let mut f = Forces {
            driving: self.weight - nw,
            d_driving_dh: -dnw,
            wall_friction: self.outer_perimeter * outer,
            dr: [self.outer_perimeter * d_outer, 0.0, 0.0],
            ..Default::default()
        };
        for (i, c) in self.chambers.iter().enumerate() {
            let r = self.chamber_resistance(c, pose.local_depth(c), e[i], layers[i]);
            f.wall_friction += r.plug_friction;
            f.blade += r.blade;
            f.moment_n += r.blade * c.y;
            f.moment_e += r.blade * c.x;
            let k = r.d_blade_dh + r.d_plug_dh;
            f.dr[0] += k;
            f.dr[1] += k * c.y;
            f.dr[2] += k * c.x;
            let kj = r.d_blade_dh;
            f.dmn[0] += kj * c.y;
            f.dmn[1] += kj * c.y * c.y;
            f.dmn[2] += kj * c.y * c.x;
            f.dme[0] += kj * c.x;
            f.dme[1] += kj * c.x * c.y;
            f.dme[2] += kj * c.x * c.x;
            let rate = e_rate[i];
            f.dr_dt += (r.d_blade_de + r.d_plug_de) * rate;
            f.dmn_dt += r.d_blade_de * rate * c.y;
            f.dme_dt += r.d_blade_de * rate * c.x;
        }
        f
    }

    /// The loads of [`Model::forces`], the same to the last bit, without the
    /// derivatives (which the optimiser then drops from the inlined chamber terms).
    pub fn loads(&self, pose: &Pose, e: &[f64], layers: &[usize]) -> Loads {
        let (nw, _) = self.buoyancy(pose.h);
        let (outer, _, _) = self.soil.friction(self.outer_soil_depth, pose.h);
        let mut f = Loads {
            driving: self.weight - nw,
            wall_friction: self.outer_perimeter * outer,
            ..Default::default()
        };
        for (i, c) in self.chambers.iter().enumerate() {
            let r = self.chamber_resistance(c, pose.local_depth(c), e[i], layers[i]);
            f.wall_friction += r.plug_friction;
            f.blade += r.blade;
            f.moment_n += r.blade * c.y;
            f.moment_e += r.blade * c.x;
        }
        f
    }

    /// Forces at a pose with its own blade layers and no digging: a snapshot.
    pub fn forces_at(&self, pose: &Pose, e: &[f64]) -> Forces {
        let mut layers = Vec::with_capacity(self.chambers.len());
        self.blade_layers(pose, &mut layers);
        let rates = vec![0.0; self.chambers.len()];
        self.forces(pose, e, &rates, &layers)
    }

    /// Tilt stiffness `k_θ = ½·D·H` (below eq. 21).
    #[inline]
    pub fn tilt_stiffness(&self, driving: f64) -> f64 {
        0.5 * driving * self.height
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sb() -> SiteConfig {
        let case: serde_json::Value =
            serde_json::from_str(include_str!("../../../cases/sb-pump-station.json")).unwrap();
        serde_json::from_value(case["site"].clone()).unwrap()
    }

    #[test]
    fn undrained_excavation_buoys_the_wall_below_groundwater() {
        let mut site = sb();
        site.soil.excavation = Excavation::Undrained;
        site.soil.groundwater_depth_m = 1.0;
        let model = Model::new(&site);
        // γ_w·π(d1² − d2²)/4·(h − z_w) = 10·π(52.4² − 50²)/4·(8 − 1)
        let wall = PI * (52.4f64.powi(2) - 50.0f64.powi(2)) / 4.0;
        let (nw, dnw) = model.buoyancy(8.0);
        assert!((nw - 10.0 * wall * 7.0).abs() < 1e-9, "{nw}");
        assert!((dnw - 10.0 * wall).abs() < 1e-9);
        assert_eq!(model.buoyancy(0.5), (0.0, 0.0));
        // K_s = (G − N_w)/R: the same resistance, less driving force.
        let e = model.soil_surfaces(&vec![500.0; site.chambers.len()]);
        let pose = Pose {
            h: 8.0,
            ..Default::default()
        };
        let undrained = model.forces_at(&pose, &e);
        site.soil.excavation = Excavation::Drained;
        let drained = Model::new(&site).forces_at(&pose, &e);
        assert_eq!(undrained.resistance(), drained.resistance());
        assert!((undrained.driving - (site.caisson.weight_kn - nw)).abs() < 1e-9);
        assert!(undrained.sinking_coefficient() < drained.sinking_coefficient());
    }

    #[test]
    fn an_interior_chamber_adds_neither_blade_nor_plug_resistance() {
        let model = Model::new(&sb());
        let mut interior = model.chambers[0].clone();
        interior.blade = 0.0;
        assert_eq!(
            model.chamber_resistance(&interior, 8.0, 6.0, 5),
            ChamberResistance::default()
        );
    }
}
