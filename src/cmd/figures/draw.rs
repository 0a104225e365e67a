//! One figure as a PNG: mean lines with +- std bands and dashed BC-only levels, one colour
//! per config.

use std::path::Path;

use plotters::prelude::*;

use super::group::{Group, mean_std};
use super::table::{Figure, Metric};
use crate::cmd::plot::PALETTE;

/// Mean lines with +- std bands and (on a return figure) dashed BC-only levels, one colour
/// per config.
pub(super) fn draw(groups: &[(Group, &str)], figure: &Figure, path: &Path) -> anyhow::Result<()> {
    let y_max = figure.y_max;
    let bands: Vec<Vec<(f64, f64, f64)>> = groups.iter().map(|(g, _)| g.band()).collect();
    let max_x = bands
        .iter()
        .flat_map(|b| b.iter().map(|p| p.0))
        .fold(1.0, f64::max);
    let root = BitMapBackend::new(path, (900, 540)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(figure.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..max_x / 1e6, 0.0..y_max)
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc("frames (millions)")
        .y_desc(figure.metric.axis_label())
        .draw()
        .map_err(plot_error)?;
    for (i, ((group, label), band)) in groups.iter().zip(&bands).enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let thin = thin_out(band, 600);
        let mut outline: Vec<(f64, f64)> = thin
            .iter()
            .map(|p| (p.0 / 1e6, (p.1 + p.2).min(y_max)))
            .collect();
        outline.extend(thin.iter().rev().map(|p| (p.0 / 1e6, (p.1 - p.2).max(0.0))));
        if outline.len() > 2 {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline,
                    colour.mix(0.18).filled(),
                )))
                .map_err(plot_error)?;
        }
        let legend = format!("{label} (n={})", group.seeds.len());
        chart
            .draw_series(LineSeries::new(
                thin.iter().map(|p| (p.0 / 1e6, p.1)),
                colour.stroke_width(2),
            ))
            .map_err(plot_error)?
            .label(legend)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        let bc_only: Vec<f64> = group.seeds.iter().filter_map(|s| s.bc_only).collect();
        if figure.metric == Metric::Return && !bc_only.is_empty() {
            let (level, _) = mean_std(&bc_only);
            chart
                .draw_series(DashedLineSeries::new(
                    [(0.0, level), (max_x / 1e6, level)],
                    8,
                    6,
                    colour.stroke_width(1),
                ))
                .map_err(plot_error)?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(plot_error)?;
    root.present().map_err(plot_error)?;
    Ok(())
}

/// At most about `max` points, evenly strided, the last one kept: a 10M-frame run has 4,883
/// rows, more than a 900-pixel chart can show.
pub(super) fn thin_out(band: &[(f64, f64, f64)], max: usize) -> Vec<(f64, f64, f64)> {
    let stride = band.len().div_ceil(max).max(1);
    let mut out: Vec<_> = band.iter().step_by(stride).copied().collect();
    if let Some(&last) = band.last()
        && out.last() != Some(&last)
    {
        out.push(last);
    }
    out
}

fn plot_error<E: std::fmt::Display>(error: E) -> anyhow::Error {
    anyhow::anyhow!("drawing the figure: {error}")
}
