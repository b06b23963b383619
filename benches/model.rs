//! The model's cost on the SB case: one 12-hour shift (the prediction after every
//! reading) and the 35-day replay; and the plain small-step RK4 reference on the same
//! shift, to show what the creep shortcut saves.

use caisson_watch::model::advice::advise_shift;
use caisson_watch::model::validate::volumes_in_order;
use caisson_watch::model::{
    Model, Pose, Simulation, SimulationRequest, assess, dig_steps, simulate,
};
use criterion::{Criterion, criterion_group, criterion_main};
use serde_json::Value;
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

criterion_group!(benches, bench);
criterion_main!(benches);
