//! Rules a site config, a state and a plan must keep before the model runs on them.
//!
//! Every error names the offending field by its JSON path (`soil.layers[2].top_m`),
//! so a tablet or a script can point at it.

use std::collections::{BTreeMap, HashSet};

use super::config::SiteConfig;
use super::request::{Plan, SimulationRequest, State};

/// Longest simulation horizon accepted (60 days), so one request cannot hog a core.
pub const MAX_HORIZON_H: f64 = 1440.0;
/// Most output samples one simulation may return.
pub const MAX_SAMPLES: f64 = 100_000.0;
/// Most soil layers and chambers a site may have: every model evaluation visits
/// each, so these bound what one request can cost.
pub const MAX_LAYERS: usize = 64;
pub const MAX_CHAMBERS: usize = 64;
/// Most steps one plan may have.
pub const MAX_PLAN_STEPS: usize = 1000;
/// Longest layer or chamber id.
const MAX_ID_CHARS: usize = 32;
/// A week: a reminder further apart than that is none.
const MAX_REMIND_AFTER_MIN: f64 = 7.0 * 24.0 * 60.0;
/// Longest span a rate is taken over (h): a month's mean is no alarm any more.
const MAX_RATE_WINDOW_H: f64 = 30.0 * 24.0;
/// Longest `alerts.stuck_h`: each reading looks back over twice it (a 10-minute
/// feed's 864 readings at most).
const MAX_STUCK_H: f64 = 72.0;
/// Largest tilt accepted in a state (degrees): beyond this the small-angle model is meaningless.
pub const MAX_TILT_DEG: f64 = 10.0;
/// Deepest state accepted (m).
pub const MAX_DEPTH_M: f64 = 200.0;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ValidationError {
    pub field: String,
    pub message: String,
}

impl ValidationError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }

    /// The same error under a parent field (`site` + `caisson.weight_kn`).
    pub fn within(self, parent: &str) -> Self {
        Self {
            field: format!("{parent}.{}", self.field),
            message: self.message,
        }
    }
}

type Result = std::result::Result<(), ValidationError>;

/// A field's JSON path, spelled out only when there is an error to name it in:
/// a valid request is checked on every simulation, field by field.
trait Field: Copy {
    fn path(self) -> String;
}

impl Field for &str {
    fn path(self) -> String {
        self.to_string()
    }
}

/// `list[i].name`.
#[derive(Clone, Copy)]
struct Item<'a> {
    list: &'a str,
    i: usize,
    name: &'a str,
}

impl Field for Item<'_> {
    fn path(self) -> String {
        format!("{}[{}].{}", self.list, self.i, self.name)
    }
}

/// `parent.key`.
#[derive(Clone, Copy)]
struct Entry<'a, F> {
    parent: F,
    key: &'a str,
}

impl<F: Field> Field for Entry<'_, F> {
    fn path(self) -> String {
        format!("{}.{}", self.parent.path(), self.key)
    }
}

fn finite(field: impl Field, v: f64) -> Result {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::new(
            field.path(),
            "must be a finite number",
        ))
    }
}

fn positive(field: impl Field, v: f64) -> Result {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(ValidationError::new(
            field.path(),
            format!("must be > 0 (got {v})"),
        ))
    }
}

fn non_negative(field: impl Field, v: f64) -> Result {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(ValidationError::new(
            field.path(),
            format!("must be ≥ 0 (got {v})"),
        ))
    }
}

fn within(field: impl Field, v: f64, lo: f64, hi: f64) -> Result {
    finite(field, v)?;
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ValidationError::new(
            field.path(),
            format!("must be within {lo} to {hi} (got {v})"),
        ))
    }
}

pub fn validate_site(site: &SiteConfig) -> Result {
    if site.name.trim().is_empty() {
        return Err(ValidationError::new("name", "must not be empty"));
    }
    let c = &site.caisson;
    positive("caisson.weight_kn", c.weight_kn)?;
    positive("caisson.height_m", c.height_m)?;
    positive("caisson.outer_diameter_m", c.outer_diameter_m)?;
    positive("caisson.inner_diameter_m", c.inner_diameter_m)?;
    if c.inner_diameter_m >= c.outer_diameter_m {
        return Err(ValidationError::new(
            "caisson.inner_diameter_m",
            "must be below caisson.outer_diameter_m",
        ));
    }
    positive("caisson.blade_width_m", c.blade_width_m)?;
    if !(c.blade_angle_deg.is_finite() && c.blade_angle_deg > 0.0 && c.blade_angle_deg < 90.0) {
        return Err(ValidationError::new(
            "caisson.blade_angle_deg",
            "must be between 0 and 90 degrees, exclusive",
        ));
    }
    within("caisson.design_depth_m", c.design_depth_m, 0.0, MAX_DEPTH_M)?;
    if let Some(u) = c.outer_perimeter_m {
        positive("caisson.outer_perimeter_m", u)?;
    }
    if let Some(a) = c.wall_plan_area_m2 {
        positive("caisson.wall_plan_area_m2", a)?;
    }

    let s = &site.soil;
    if s.layers.is_empty() {
        return Err(ValidationError::new(
            "soil.layers",
            "needs at least one layer",
        ));
    }
    at_most("soil.layers", s.layers.len(), MAX_LAYERS)?;
    let mut ids = HashSet::new();
    let last = s.layers.len() - 1;
    for (i, l) in s.layers.iter().enumerate() {
        let f = |name| Item {
            list: "soil.layers",
            i,
            name,
        };
        an_id(f("id"), &l.id)?;
        if !ids.insert(l.id.as_str()) {
            return Err(ValidationError::new(
                f("id").path(),
                format!("duplicate layer id {:?}", l.id),
            ));
        }
        finite(f("top_m"), l.top_m)?;
        let expected_top = if i == 0 {
            0.0
        } else {
            s.layers[i - 1].bottom_m.unwrap_or(f64::NAN)
        };
        if l.top_m != expected_top {
            let msg = if i == 0 {
                "the first layer must start at 0".to_string()
            } else {
                format!(
                    "must equal the previous layer's bottom_m ({expected_top}): layers must be contiguous"
                )
            };
            return Err(ValidationError::new(f("top_m").path(), msg));
        }
        match l.bottom_m {
            None if i != last => {
                return Err(ValidationError::new(
                    f("bottom_m").path(),
                    "only the last layer may be unbounded (null)",
                ));
            }
            Some(b) => {
                finite(f("bottom_m"), b)?;
                if b <= l.top_m {
                    return Err(ValidationError::new(
                        f("bottom_m").path(),
                        "must be below top_m",
                    ));
                }
            }
            None => {}
        }
        positive(f("unit_weight_kn_m3"), l.unit_weight_kn_m3)?;
        // tan(1.4 φ) in N_γ needs 1.4 φ < 90°; 50° keeps every factor well inside its domain.
        within(f("friction_angle_deg"), l.friction_angle_deg, 0.0, 50.0)?;
        non_negative(f("cohesion_kpa"), l.cohesion_kpa)?;
        if l.friction_angle_deg == 0.0 && l.cohesion_kpa == 0.0 {
            // It could not bear the blade at all, and K_s would be infinite.
            return Err(ValidationError::new(
                f("cohesion_kpa").path(),
                "a layer needs a friction angle or a cohesion above 0",
            ));
        }
        non_negative(f("skin_friction_kpa"), l.skin_friction_kpa)?;
    }
    within(
        "soil.wall_friction_angle_deg",
        s.wall_friction_angle_deg,
        0.0,
        50.0,
    )?;
    non_negative("soil.friction_ramp_depth_m", s.friction_ramp_depth_m)?;
    within(
        "soil.initial_inner_soil_depth_m",
        s.initial_inner_soil_depth_m,
        0.0,
        MAX_DEPTH_M,
    )?;
    within(
        "soil.outer_soil_depth_m",
        s.outer_soil_depth_m,
        0.0,
        MAX_DEPTH_M,
    )?;
    within(
        "soil.groundwater_depth_m",
        s.groundwater_depth_m,
        0.0,
        MAX_DEPTH_M,
    )?;
    positive("soil.water_unit_weight_kn_m3", s.water_unit_weight_kn_m3)?;

    let k = &site.coefficients;
    positive("coefficients.k_m", k.k_m)?;
    positive("coefficients.k_mp", k.k_mp)?;
    positive("coefficients.gravity_m_s2", k.gravity_m_s2)?;
    non_negative(
        "coefficients.sinking_damping_per_s",
        k.sinking_damping_per_s,
    )?;
    non_negative("coefficients.tilt_damping_per_s", k.tilt_damping_per_s)?;
    positive("coefficients.blade_factor", k.blade_factor)?;
    positive("coefficients.friction_factor", k.friction_factor)?;

    if site.chambers.is_empty() {
        return Err(ValidationError::new(
            "chambers",
            "needs at least one chamber",
        ));
    }
    at_most("chambers", site.chambers.len(), MAX_CHAMBERS)?;
    let mut ids = HashSet::new();
    for (i, ch) in site.chambers.iter().enumerate() {
        let f = |name| Item {
            list: "chambers",
            i,
            name,
        };
        an_id(f("id"), &ch.id)?;
        if !ids.insert(ch.id.as_str()) {
            return Err(ValidationError::new(
                f("id").path(),
                format!("duplicate chamber id {:?}", ch.id),
            ));
        }
        positive(f("plan_area_m2"), ch.plan_area_m2)?;
        non_negative(f("blade_length_m"), ch.blade_length_m)?;
        let r = c.outer_diameter_m;
        within(f("x_m"), ch.x_m, -r, r)?;
        within(f("y_m"), ch.y_m, -r, r)?;
    }
    if !site.chambers.iter().any(|ch| ch.blade_length_m > 0.0) {
        return Err(ValidationError::new(
            "chambers",
            "at least one chamber needs blade_length_m > 0",
        ));
    }

    let a = &site.alerts;
    positive("alerts.ks_high", a.ks_high)?;
    positive("alerts.sudden_sinking_m", a.sudden_sinking_m)?;
    positive(
        "alerts.sudden_sinking_window_min",
        a.sudden_sinking_window_min,
    )?;
    positive("alerts.max_level_diff_m", a.max_level_diff_m)?;
    positive("alerts.stale_after_h", a.stale_after_h)?;
    positive("alerts.rate_window_h", a.rate_window_h)?;
    within(
        "alerts.rate_window_h",
        a.rate_window_h,
        0.0,
        MAX_RATE_WINDOW_H,
    )?;
    let optional = [
        ("alerts.sinking_rate_m_per_day", a.sinking_rate_m_per_day),
        ("alerts.tilt_rate_mm_per_day", a.tilt_rate_mm_per_day),
        ("alerts.stuck_h", a.stuck_h),
    ];
    for (field, limit) in optional {
        if let Some(limit) = limit {
            positive(field, limit)?;
        }
    }
    if let Some(stuck_h) = a.stuck_h {
        within("alerts.stuck_h", stuck_h, 0.0, MAX_STUCK_H)?;
    }
    if let Some(margin) = a.overshoot_margin_m {
        non_negative("alerts.overshoot_margin_m", margin)?;
        // Amber is the wider margin: it comes first as the blade nears the design depth.
        if let Some(amber) = a.amber.overshoot
            && amber <= margin
        {
            return Err(ValidationError::new(
                "alerts.amber.overshoot",
                format!("must be above its red margin {margin} (got {amber})"),
            ));
        }
    }
    for (name, amber, red) in [
        ("ks_high", a.amber.ks_high, Some(a.ks_high)),
        ("tilt", a.amber.tilt, Some(a.max_level_diff_m)),
        (
            "sudden_sinking",
            a.amber.sudden_sinking,
            Some(a.sudden_sinking_m),
        ),
        (
            "sinking_rate",
            a.amber.sinking_rate,
            a.sinking_rate_m_per_day,
        ),
        ("tilt_rate", a.amber.tilt_rate, a.tilt_rate_mm_per_day),
        ("stuck", a.amber.stuck, a.stuck_h),
        ("overshoot", a.amber.overshoot, a.overshoot_margin_m),
    ] {
        if let Some(amber) = amber {
            let Some(red) = red else {
                return Err(ValidationError::new(
                    format!("alerts.amber.{name}"),
                    "needs its red limit (the kind is off without it)",
                ));
            };
            let field = format!("alerts.amber.{name}");
            positive(field.as_str(), amber)?;
            if name != "overshoot" && amber >= red {
                return Err(ValidationError::new(
                    field,
                    format!("must be below its red limit {red} (got {amber})"),
                ));
            }
        }
    }
    for (name, band) in [
        ("ks_high", a.deadband.ks_high),
        ("tilt", a.deadband.tilt),
        ("sudden_sinking", a.deadband.sudden_sinking),
        ("sinking_rate", a.deadband.sinking_rate),
        ("tilt_rate", a.deadband.tilt_rate),
        ("stuck", a.deadband.stuck),
        ("overshoot", a.deadband.overshoot),
    ] {
        if let Some(band) = band {
            non_negative(format!("alerts.deadband.{name}").as_str(), band)?;
        }
    }
    within(
        "alerts.remind_after_min",
        a.remind_after_min,
        0.0,
        MAX_REMIND_AFTER_MIN,
    )?;
    positive("shift_hours", site.shift_hours)?;
    if site.shift_hours > MAX_HORIZON_H {
        return Err(ValidationError::new(
            "shift_hours",
            format!("must be at most {MAX_HORIZON_H} h"),
        ));
    }
    within(
        "planned_rate_m_per_day",
        site.planned_rate_m_per_day,
        0.0,
        20.0,
    )?;
    if site.recalibrate_every_readings == Some(0) {
        return Err(ValidationError::new(
            "recalibrate_every_readings",
            "must be at least 1 (leave it out to calibrate only on request)",
        ));
    }
    positive("plan_lookback_h", site.plan_lookback_h)?;
    within("plan_lookback_h", site.plan_lookback_h, 0.0, MAX_HORIZON_H)
}

fn at_most(field: &str, n: usize, max: usize) -> Result {
    if n > max {
        return Err(ValidationError::new(
            field,
            format!("has {n} entries; at most {max}"),
        ));
    }
    Ok(())
}

/// Ids name chambers and layers in URLs, CSV headers and the page's markup.
fn an_id(field: impl Field, id: &str) -> Result {
    let ok = (1..=MAX_ID_CHARS).contains(&id.len())
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'.' | b'-'));
    if ok {
        Ok(())
    } else {
        Err(ValidationError::new(
            field.path(),
            format!("{id:?} must be 1 to {MAX_ID_CHARS} letters, digits, '_', '.' or '-'"),
        ))
    }
}

fn known_chambers<'a>(
    site: &SiteConfig,
    field: impl Field,
    map: impl IntoIterator<Item = (&'a String, &'a f64)>,
) -> Result {
    for (id, v) in map {
        let f = Entry {
            parent: field,
            key: id,
        };
        if !site.chambers.iter().any(|c| &c.id == id) {
            return Err(ValidationError::new(
                f.path(),
                format!("unknown chamber {id:?}"),
            ));
        }
        non_negative(f, *v)?;
    }
    Ok(())
}

pub fn validate_state(site: &SiteConfig, state: &State) -> Result {
    within("depth_m", state.depth_m, 0.0, MAX_DEPTH_M)?;
    within(
        "tilt_ns_deg",
        state.tilt_ns_deg,
        -MAX_TILT_DEG,
        MAX_TILT_DEG,
    )?;
    within(
        "tilt_ew_deg",
        state.tilt_ew_deg,
        -MAX_TILT_DEG,
        MAX_TILT_DEG,
    )?;
    known_chambers(site, "excavated_m3", &state.excavated_m3)
}

pub fn validate_plan(site: &SiteConfig, plan: &Plan) -> Result {
    if plan.steps.is_empty() {
        return Err(ValidationError::new("steps", "needs at least one step"));
    }
    at_most("steps", plan.steps.len(), MAX_PLAN_STEPS)?;
    for (i, step) in plan.steps.iter().enumerate() {
        let f = |name| Item {
            list: "steps",
            i,
            name,
        };
        positive(f("hours"), step.hours)?;
        known_chambers(site, f("rates_m3_per_h"), &step.rates_m3_per_h)?;
    }
    let horizon = plan.horizon_h();
    if horizon > MAX_HORIZON_H {
        return Err(ValidationError::new(
            "steps",
            format!("the plan lasts {horizon} h; at most {MAX_HORIZON_H} h (60 days) is simulated"),
        ));
    }
    Ok(())
}

pub fn validate_request(req: &SimulationRequest) -> Result {
    validate_site(&req.site).map_err(|e| e.within("site"))?;
    validate_state(&req.site, &req.state).map_err(|e| e.within("state"))?;
    validate_plan(&req.site, &req.plan).map_err(|e| e.within("plan"))?;
    positive("output_interval_min", req.output_interval_min)?;
    if req.plan.horizon_h() * 60.0 / req.output_interval_min > MAX_SAMPLES {
        return Err(ValidationError::new(
            "output_interval_min",
            format!("too small for the plan's horizon: at most {MAX_SAMPLES} samples are returned"),
        ));
    }
    Ok(())
}

/// Per-chamber volumes in the site's chamber order, missing ones as 0.
pub fn volumes_in_order(site: &SiteConfig, map: &BTreeMap<String, f64>) -> Vec<f64> {
    site.chambers
        .iter()
        .map(|c| map.get(&c.id).copied().unwrap_or(0.0))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request() -> SimulationRequest {
        let worked: serde_json::Value =
            serde_json::from_str(include_str!("../../../cases/sb-worked-values.json")).unwrap();
        serde_json::from_value(worked["simulation"]["request"].clone()).unwrap()
    }

    fn field_of(req: &SimulationRequest) -> String {
        validate_request(req).unwrap_err().field
    }

    #[test]
    fn errors_name_the_field_by_its_json_path() {
        assert_eq!(validate_request(&request()), Ok(()));
        let mut req = request();
        req.site.soil.layers[2].cohesion_kpa = -1.0;
        assert_eq!(field_of(&req), "site.soil.layers[2].cohesion_kpa");
        let mut req = request();
        req.site.chambers[3].y_m = f64::NAN;
        assert_eq!(field_of(&req), "site.chambers[3].y_m");
        let mut req = request();
        req.state.excavated_m3.insert("C2".into(), -5.0);
        assert_eq!(field_of(&req), "state.excavated_m3.C2");
        let mut req = request();
        req.plan.steps[0].rates_m3_per_h.insert("C9".into(), -1.0);
        assert_eq!(field_of(&req), "plan.steps[0].rates_m3_per_h.C9");
        let mut req = request();
        req.plan.steps[0].hours = 0.0;
        assert_eq!(field_of(&req), "plan.steps[0].hours");
    }

    #[test]
    fn sizes_and_ids_are_bounded() {
        let mut req = request();
        let layer = req.site.soil.layers[0].clone();
        req.site.soil.layers = vec![layer; MAX_LAYERS + 1];
        assert_eq!(field_of(&req), "site.soil.layers");
        let mut req = request();
        let chamber = req.site.chambers[0].clone();
        req.site.chambers = vec![chamber; MAX_CHAMBERS + 1];
        assert_eq!(field_of(&req), "site.chambers");
        let mut req = request();
        let step = req.plan.steps[0].clone();
        req.plan.steps = vec![step; MAX_PLAN_STEPS + 1];
        assert_eq!(field_of(&req), "plan.steps");
        for bad in ["", "C<1>", "C\"1", &"C".repeat(33)] {
            let mut req = request();
            req.site.chambers[2].id = bad.to_string();
            assert_eq!(field_of(&req), "site.chambers[2].id", "{bad:?}");
        }
        let mut req = request();
        req.output_interval_min = req.plan.horizon_h() * 60.0 / (MAX_SAMPLES + 1.0);
        assert_eq!(field_of(&req), "output_interval_min");
        let mut req = request();
        req.site.soil.layers[1].id = "2 1".into();
        assert_eq!(field_of(&req), "site.soil.layers[1].id");
        let mut req = request();
        req.site.chambers[0].id = "North_1.a-b".into();
        req.state.excavated_m3 = Default::default();
        req.plan
            .steps
            .iter_mut()
            .for_each(|s| s.rates_m3_per_h.clear());
        assert_eq!(validate_request(&req), Ok(()));
    }
}
