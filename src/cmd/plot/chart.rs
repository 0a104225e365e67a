//! The PNG charts: labelled return lines with a legend, a run's curve, several runs in one
//! chart, and the palette the figures share.

use std::path::Path;

use plotters::prelude::*;

use super::{Series, XAxis};

/// A run's curve as a PNG: the training return (full 100-episode windows) and, when the
/// run had an evaluator, the test return, against frames.
pub fn write_curve(
    train: &[(f64, f64)],
    test: &[(f64, f64)],
    title: &str,
    path: &Path,
) -> anyhow::Result<()> {
    let mut curves = vec![("train return_mean100".to_owned(), train.to_vec())];
    if !test.is_empty() {
        curves.push(("test return".to_owned(), test.to_vec()));
    }
    draw_lines(curves, XAxis::Frames, "return", title, path)
}

/// Colours of the series in a chart, in order.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
];

/// Several runs' return_mean100 against `axis` in one PNG, with a legend.
pub fn write_chart(series: &[Series], axis: XAxis, title: &str, path: &Path) -> anyhow::Result<()> {
    let curves: Vec<(String, Vec<(f64, f64)>)> = series
        .iter()
        .map(|s| {
            let xy = s.xy(axis).into_iter().filter(|p| p.0.is_finite()).collect();
            (s.label.clone(), xy)
        })
        .collect();
    draw_lines(curves, axis, "return_mean100", title, path)
}

/// Labelled lines in one PNG with a legend; y from min(0, lowest) to max(1, highest).
fn draw_lines(
    curves: Vec<(String, Vec<(f64, f64)>)>,
    axis: XAxis,
    y_label: &str,
    title: &str,
    path: &Path,
) -> anyhow::Result<()> {
    let all = curves.iter().flat_map(|(_, xy)| xy.iter());
    let max_x = all.clone().map(|p| p.0).fold(1e-9, f64::max);
    let (lo, hi) = all
        .map(|p| p.1)
        .fold((0.0f64, 1.0f64), |(lo, hi), r| (lo.min(r), hi.max(r)));
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..max_x, lo..hi)
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .x_desc(axis.label())
        .y_desc(y_label)
        .draw()
        .map_err(plot_error)?;
    for (i, (label, xy)) in curves.into_iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(xy, colour.stroke_width(2)))
            .map_err(plot_error)?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(plot_error)?;
    root.present().map_err(plot_error)?;
    Ok(())
}

/// A bar chart of counts (one bar per labelled bin, e.g. episode-length ranges) as a PNG.
pub fn write_bars(
    bars: &[(String, u64)],
    x_label: &str,
    y_label: &str,
    title: &str,
    path: &Path,
) -> anyhow::Result<()> {
    let highest = bars.iter().map(|bar| bar.1).max().unwrap_or(0).max(1);
    let slots = bars.len().max(1);
    let root = BitMapBackend::new(path, (800, 400)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_error)?;
    // Segmented x: each bin is a slot whose label sits at its centre (a segmented
    // `0..n` has n + 1 slots, its end included).
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(
            (0..slots - 1).into_segmented(),
            0..highest + highest / 10 + 1,
        )
        .map_err(plot_error)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(slots)
        .x_label_formatter(&|value| match value {
            SegmentValue::CenterOf(index) => bars
                .get(*index)
                .map(|bar| bar.0.clone())
                .unwrap_or_default(),
            _ => String::new(),
        })
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()
        .map_err(plot_error)?;
    chart
        .draw_series(bars.iter().enumerate().map(|(index, bar)| {
            let mut rect = Rectangle::new(
                [
                    (SegmentValue::Exact(index), 0),
                    (SegmentValue::Exact(index + 1), bar.1),
                ],
                PALETTE[0].filled(),
            );
            // A small gap between neighbouring bars.
            rect.set_margin(0, 0, 4, 4);
            rect
        }))
        .map_err(plot_error)?;
    root.present().map_err(plot_error)?;
    Ok(())
}

fn plot_error<E: std::fmt::Display>(error: E) -> anyhow::Error {
    anyhow::anyhow!("drawing a chart: {error}")
}
