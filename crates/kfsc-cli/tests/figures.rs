//! The figures' axes and annotations (issue 16): the end sample lengths are labelled, no tick
//! label is drawn twice, fig3 gives each box's trial count, and a run of one sample length
//! draws the distribution of J over its trials.

use std::path::Path;

mod common;
use common::{kfsc, scratch};

fn run(dir: &Path, samples: &str, trials: &str) {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/paper.toml");
    let out =
        kfsc(&["run", spec.to_str().unwrap(), "--samples", samples, "--trials", trials, "-o", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// The texts of an SVG's `<text>` elements.
fn texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| Some(t.split_once('>')?.1.split_once("</text>")?.0.trim().to_string()))
        .collect()
}

#[test]
fn sample_length_axes_label_both_ends_once() {
    let d = scratch("fig-ends");
    run(&d, "1000,4000", "6");
    for fig in ["fig2.svg", "fig_bounds.svg"] {
        let t = texts(&std::fs::read_to_string(d.join(fig)).unwrap());
        for end in ["1000", "4000"] {
            let count = t.iter().filter(|s| *s == end).count();
            // fig2 has two panels, each labelling both ends once.
            assert_eq!(count, if fig == "fig2.svg" { 2 } else { 1 }, "{fig}: {end} in {t:?}");
        }
    }
    let fig3 = texts(&std::fs::read_to_string(d.join("fig3.svg")).unwrap());
    assert!(fig3.iter().any(|s| s == "T = 1000") && fig3.iter().any(|s| s == "T = 4000"), "{fig3:?}");
}

#[test]
fn fig3_counts_the_trials_in_each_box() {
    let d = scratch("fig-counts");
    run(&d, "300,2000", "12");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("report.json")).unwrap()).unwrap();
    let t = texts(&std::fs::read_to_string(d.join("fig3.svg")).unwrap());
    let counts: Vec<&String> = t.iter().filter(|s| s.starts_with("n = ")).collect();
    let conditioned: u64 =
        report["per_samples"].as_array().unwrap().iter().map(|s| s["conditioned_count"].as_u64().unwrap()).sum();
    // At T = 300 some trials fall in the event; the CE boxes hold all of them, the robust
    // boxes those whose robust design succeeded.
    assert!(conditioned > 0, "{report}");
    let boxed: u64 = counts.iter().map(|s| s[4..].parse::<u64>().unwrap()).sum();
    assert!(boxed >= conditioned && boxed <= 2 * conditioned, "{counts:?} vs {conditioned}");
}

#[test]
fn a_one_length_run_draws_the_distribution_over_its_trials() {
    let d = scratch("fig-one");
    run(&d, "3000", "9");
    let t = texts(&std::fs::read_to_string(d.join("fig2.svg")).unwrap());
    assert!(t.iter().any(|s| s.contains("9 trial(s) at T = 3000")), "{t:?}");
    assert!(t.iter().any(|s| s == "CE filter (9 trials)") && t.iter().any(|s| s.starts_with("median ")), "{t:?}");
    // The y axis is labelled: at least two round-number ticks.
    assert!(t.iter().filter(|s| s.parse::<f64>().is_ok()).count() >= 2, "{t:?}");
    let b = texts(&std::fs::read_to_string(d.join("fig_bounds.svg")).unwrap());
    assert!(b.iter().any(|s| s == "CE: achieved J" || s == "CE: achieved J: none"), "{b:?}");
}
