//! Unit tests of the figures: mean and sample std, the table's configs exist, thinning.

use std::path::Path;

use super::draw::thin_out;
use super::group::mean_std;
use super::table::FIGURES;

#[test]
fn mean_and_sample_std() {
    let (mean, std) = mean_std(&[1.0, 2.0, 3.0]);
    assert_eq!(mean, 2.0);
    assert!((std - 1.0).abs() < 1e-12);
    assert_eq!(mean_std(&[0.5]), (0.5, 0.0));
}

#[test]
fn every_figure_names_configs_that_exist() {
    for figure in FIGURES {
        for (config, _) in figure.lines {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("configs")
                .join(format!("{config}.toml"));
            assert!(
                path.is_file(),
                "{}: {} missing",
                figure.name,
                path.display()
            );
        }
    }
}

#[test]
fn thinning_keeps_the_last_point() {
    let band: Vec<_> = (0..1000).map(|i| (i as f64, 0.0, 0.0)).collect();
    let thin = thin_out(&band, 300);
    assert!(thin.len() <= 335);
    assert_eq!(thin.last().unwrap().0, 999.0);
}
