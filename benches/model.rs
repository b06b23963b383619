//! The model's cost on the SB case: one 12-hour shift (the prediction after every
//! reading) and the 35-day replay; the states the load benchmark posts, as the
//! server models each of them; and the plain small-step RK4 reference on the same
//! shift, to show what the creep shortcut saves; and the prediction after a reading
//! with and without its band.

use caisson_watch::model::advice::advise_shift;
use caisson_watch::model::band::{FitUncertainty, band};
use caisson_watch::model::request::{Plan, PlanStep, State, default_interval};
use caisson_watch::model::validate::volumes_in_order;
use caisson_watch::model::{
    Model, Pose, Simulation, SimulationRequest, assess, dig_steps, simulate,
};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use serde_json::Value;
use std::collections::BTreeMap;
use std::hint::black_box;

fn shift_request() -> SimulationRequest {
    let worked: Value =
        serde_json::from_str(include_str!("../cases/sb-worked-values.json")).unwrap();
    serde_json::from_value(worked["simulation"]["request"].clone()).unwrap()
}

fn replay_request() -> SimulationRequest {
    let case: Value = serde_json::from_str(include_str!("../cases/sb-pump-station.json")).unwrap();
    SimulationRequest {
        site: serde_json::from_value(case["site"].clone()).unwrap(),
        state: serde_json::from_value(case["start_state"].clone()).unwrap(),
        plan: serde_json::from_value(case["replay_plan"].clone()).unwrap(),
        output_interval_min: 10.0,
    }
}

/// The request the server models after the `k`-th reading of the load benchmark
/// (examples/load.rs): a reading every 10 min, every chamber dug at the SB replay
/// rate, the depth sinking at the paper's mean pace, tilted 0.01° north and 0.02°
/// west; the default plan is that rate for a shift (src/predict.rs).
fn load_request(k: u32) -> SimulationRequest {
    let case: Value = serde_json::from_str(include_str!("../cases/sb-pump-station.json")).unwrap();
    let site: caisson_watch::model::SiteConfig =
        serde_json::from_value(case["site"].clone()).unwrap();
    let record = &case["paper_record"];
    let start_depth = case["start_state"]["depth_m"].as_f64().unwrap();
    let sink_m_per_h = (record["final_depth_m"].as_f64().unwrap() - start_depth)
        / (record["days"].as_f64().unwrap() * 24.0);
    let rate = case["replay_plan"]["steps"][0]["rates_m3_per_h"]["C1"]
        .as_f64()
        .unwrap();
    let hours = f64::from(k) * 10.0 / 60.0;
    let each = |v: f64| -> BTreeMap<String, f64> {
        site.chambers.iter().map(|c| (c.id.clone(), v)).collect()
    };
    SimulationRequest {
        state: State {
            depth_m: start_depth + sink_m_per_h * hours,
            tilt_ns_deg: 0.01,
            tilt_ew_deg: -0.02,
            excavated_m3: each(rate * hours),
        },
        plan: Plan {
            steps: vec![PlanStep {
                hours: site.shift_hours,
                rates_m3_per_h: each(rate),
            }],
        },
        output_interval_min: default_interval(),
        site,
    }
}

/// Two chambers dug far ahead of the others, shallow: the advice must bisect the
/// tilt share it can correct.
fn lopsided_state() -> State {
    State {
        depth_m: 4.07,
        tilt_ns_deg: 0.01,
        tilt_ew_deg: -0.02,
        excavated_m3: [("C1".to_string(), 1070.0), ("C2".to_string(), 600.0)].into(),
    }
}

fn bench_load(c: &mut Criterion) {
    let mut group = c.benchmark_group("load");
    // The 10th, 100th and 300th reading: blade in layers 2-2, 3-1 and 3-2.
    for k in [10, 100, 300] {
        let req = load_request(k);
        group.bench_with_input(BenchmarkId::new("simulate", k), &req, |b, req| {
            b.iter(|| simulate(black_box(req)).unwrap())
        });
        group.bench_with_input(BenchmarkId::new("advise_shift", k), &req, |b, req| {
            b.iter(|| advise_shift(black_box(&req.site), black_box(&req.state)))
        });
        group.bench_with_input(BenchmarkId::new("assess", k), &req, |b, req| {
            b.iter(|| assess(black_box(&req.site), black_box(&req.state)))
        });
    }
    let site = load_request(0).site;
    let lopsided = lopsided_state();
    group.bench_function("advise_shift_lopsided", |b| {
        b.iter(|| advise_shift(black_box(&site), black_box(&lopsided)))
    });
    group.finish();
}

fn bench(c: &mut Criterion) {
    let shift = shift_request();
    c.bench_function("sb_12h_shift", |b| {
        b.iter(|| simulate(black_box(&shift)).unwrap())
    });
    // What every prediction adds: the digging advice for the next shift.
    let end = simulate(&shift).unwrap().final_point;
    let mut after = shift.state.clone();
    after.depth_m = end.depth_m;
    after.tilt_ns_deg = end.tilt_ns_deg;
    for (id, rate) in &shift.plan.steps[0].rates_m3_per_h {
        *after.excavated_m3.get_mut(id).unwrap() += rate * shift.plan.horizon_h();
    }
    c.bench_function("sb_shift_advice", |b| {
        b.iter(|| advise_shift(black_box(&shift.site), black_box(&after)))
    });
    c.bench_function("sb_assess", |b| {
        b.iter(|| assess(black_box(&shift.site), black_box(&after)))
    });
    let replay = replay_request();
    c.bench_function("sb_35_day_replay", |b| {
        b.iter(|| simulate(black_box(&replay)).unwrap())
    });

    let mut group = c.benchmark_group("reference");
    group.sample_size(10);
    group.bench_function("sb_12h_shift_small_step_rk4", |b| {
        b.iter(|| {
            let model = Model::new(&shift.site);
            let volumes = volumes_in_order(&shift.site, &shift.state.excavated_m3);
            let mut sim = Simulation::new(&model, Pose::of(&shift.state), &volumes).reference();
            sim.run(
                &dig_steps(&shift.site, &shift.plan),
                shift.output_interval_min * 60.0,
            )
            .expect("the reference has no work limit");
            sim.response(&shift.site.alerts)
        })
    });
    group.finish();
}

/// What the service computes after a reading: the shift, the state's assessment and
/// the advice, and with `fit` the band.
fn prediction(req: &SimulationRequest, fit: Option<&FitUncertainty>) -> f64 {
    let simulation = simulate(req).unwrap();
    let current = assess(&req.site, &req.state);
    let advice = advise_shift(&req.site, &req.state);
    let band = fit.and_then(|fit| band(req, &simulation, fit));
    black_box((&current, &advice, &band));
    simulation.final_point.depth_m
}

fn bench_band(c: &mut Criterion) {
    // About what a fortnight of readings with 4 mm survey noise leaves: each factor
    // known to 1 %, correlated.
    let fit = FitUncertainty {
        log_factor_covariance: [[1e-4, 5e-5], [5e-5, 1e-4]],
        scatter_m: 0.004,
    };
    let mut group = c.benchmark_group("band");
    for (name, req) in [
        ("sb_12h_shift", shift_request()),
        ("load_100", load_request(100)),
    ] {
        group.bench_with_input(BenchmarkId::new("prediction", name), &req, |b, req| {
            b.iter(|| prediction(black_box(req), None))
        });
        group.bench_with_input(
            BenchmarkId::new("prediction_with_band", name),
            &req,
            |b, req| b.iter(|| prediction(black_box(req), Some(&fit))),
        );
    }
    group.finish();
}

criterion_group!(benches, bench, bench_load, bench_band);
criterion_main!(benches);
