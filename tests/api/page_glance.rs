//! Issue 33, the page at a glance, in real headless Chromium (sharing
//! `helpers::browser`'s one browser at a time): the demo surveyed with noise so
//! that its band has a width, the caisson's plan, charts a tablet can read, and
//! every site at once on `/`.

use crate::helpers::TestApp;
use crate::helpers::demo::{prediction, readings};

#[tokio::test]
async fn the_demo_is_surveyed_with_noise_so_its_band_is_wider_than_a_centimetre() {
    let app = TestApp::start_with_demo().await;
    let band = prediction(&app)
        .await
        .band
        .expect("the demo is back-analysed");
    let width = band.p90_m - band.p10_m;
    assert!(width > 0.01, "p10–p90 {} – {}", band.p10_m, band.p90_m);
    // A survey's scatter: the depth does not only ever grow, as the model's does.
    let depths: Vec<f64> = readings(&app).await.iter().map(|r| r.depth_m).collect();
    assert!(depths.windows(2).any(|w| w[1] < w[0]), "{depths:?}");
}
