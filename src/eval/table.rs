//! The comparison table `taxposed eval` prints: one row per (model, racks).

use crate::eval::metrics::Summary;

/// Formats rows as a fixed-width text table (a header line, a rule, one line per row).
///
/// Columns: model, racks, episodes, K, place success (first sample), best of K, the mean success
/// over all K samples with its standard error over episodes, the success of the sample the
/// observation-only ranking puts first (`ranked@1`), mean ε_R (°) and ε_t (m) of the first sample to its closest target, the mean translation error at the observed mug's centroid
/// (`eps_c m`, free of the world frame: [`crate::geometry::pose_error::displacement_m`]), mode coverage over K samples, and the
/// prior's mean anchor mass per rack (`-` for TAX-Pose, which has no prior). Where some row has
/// the latent sweep (`eval --sweep`), three more: the mean success under the learned prior, under
/// a uniform prior (same decoder and p_A), and the share of episodes where some latent works
/// (`-` for rows without it).
pub fn format_table(rows: &[Summary]) -> String {
    let with_sweep = rows.iter().any(|r| r.sweep.is_some());
    let mut header = vec![
        "model",
        "racks",
        "episodes",
        "K",
        "place@1",
        "best@K",
        "mean@K ± se",
        "ranked@1",
        "eps_R deg",
        "eps_t m",
        "eps_c m",
        "coverage",
        "prior mass per rack",
    ];
    if with_sweep {
        header.extend(["sweep: prior", "uniform", "any latent"]);
    }
    let mut cells: Vec<Vec<String>> = Vec::with_capacity(rows.len());
    for r in rows {
        let mass = match &r.prior_mass_per_rack {
            Some(m) => m
                .iter()
                .map(|v| format!("{v:.2}"))
                .collect::<Vec<_>>()
                .join("/"),
            None => "-".into(),
        };
        let mut row = vec![
            r.model.clone(),
            r.racks.to_string(),
            r.episodes.to_string(),
            r.samples.to_string(),
            format!("{:.2}", r.place_success),
            format!("{:.2}", r.best_of_k_success),
            match (r.sample_success, r.sample_success_se) {
                (Some(m), Some(se)) => format!("{m:.3} ± {se:.3}"),
                (Some(m), None) => format!("{m:.3}"),
                _ => "-".into(),
            },
            r.ranked_success
                .map_or_else(|| "-".into(), |v| format!("{v:.2}")),
            format_finite(r.rotation_error_deg_mean, 1),
            format_finite(r.translation_error_m_mean, 3),
            r.centroid_error_m_mean
                .map_or_else(|| "-".into(), |v| format_finite(v, 3)),
            format!("{:.2}", r.coverage),
            mass,
        ];
        if with_sweep {
            match &r.sweep {
                Some(sw) => row.extend([
                    format!("{:.3}", sw.success_under_prior),
                    format!("{:.3}", sw.uniform_share),
                    format!("{:.2}", sw.best_possible),
                ]),
                None => row.extend(["-".into(), "-".into(), "-".into()]),
            }
        }
        cells.push(row);
    }
    let mut widths: Vec<usize> = header.iter().map(|h| h.len()).collect();
    for row in &cells {
        for (w, c) in widths.iter_mut().zip(row) {
            *w = (*w).max(c.chars().count());
        }
    }
    let line = |row: Vec<&str>| {
        row.iter()
            .zip(&widths)
            .enumerate()
            .map(|(i, (c, w))| {
                if i == 0 {
                    format!("{c:<w$}")
                } else {
                    format!("{c:>w$}")
                }
            })
            .collect::<Vec<_>>()
            .join("  ")
            .trim_end()
            .to_string()
    };
    let mut out = line(header.clone());
    out.push('\n');
    out.push_str(&"-".repeat(widths.iter().sum::<usize>() + 2 * (widths.len() - 1)));
    out.push('\n');
    for row in &cells {
        out.push_str(&line(row.iter().map(String::as_str).collect()));
        out.push('\n');
    }
    out
}

fn format_finite(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "-".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(model: &str, mass: Option<Vec<f64>>) -> Summary {
        Summary {
            model: model.into(),
            racks: 2,
            episodes: 50,
            samples: 16,
            place_success: 0.86,
            best_of_k_success: 1.0,
            sample_success: Some(0.5),
            sample_success_se: Some(0.0625),
            ranked_success: Some(0.62),
            rotation_error_deg_mean: 7.25,
            rotation_error_deg_median: 5.0,
            translation_error_m_mean: 0.0153,
            translation_error_m_median: 0.01,
            centroid_error_m_mean: Some(0.0042),
            centroid_error_m_median: Some(0.004),
            coverage: 0.97,
            prior_mass_per_rack: mass,
            sweep: None,
        }
    }

    #[test]
    fn table_has_one_aligned_line_per_row() {
        let t = format_table(&[
            row("TAX-PoseD (learned prior)", Some(vec![0.48, 0.52])),
            row("TAX-Pose", None),
        ]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 4, "{t}");
        assert!(lines[0].starts_with("model"));
        assert!(lines[2].starts_with("TAX-PoseD (learned prior)"));
        assert!(
            lines[2].contains("0.86") && lines[2].contains("7.2") && lines[2].contains("0.015")
        );
        assert!(lines[2].ends_with("0.48/0.52"), "{t}");
        assert!(lines[3].ends_with('-'), "{t}");
        // Columns line up: "place@1" ends at the same column as its values.
        let end = lines[0].find("place@1").unwrap() + "place@1".len();
        assert_eq!(&lines[2][end - 4..end], "0.86");
        assert_eq!(&lines[3][end - 4..end], "0.86");
        let end = lines[0].find("ranked@1").unwrap() + "ranked@1".len();
        assert_eq!(&lines[2][end - 4..end], "0.62");
        let end = lines[0].find("eps_c m").unwrap() + "eps_c m".len();
        assert_eq!(&lines[2][end - 5..end], "0.004");
    }

    #[test]
    fn sweep_columns_appear_only_with_a_sweep() {
        assert!(!format_table(&[row("m", None)]).contains("sweep"));
        let mut with = row("TAX-PoseD (learned prior)", Some(vec![0.5, 0.5]));
        with.sweep = Some(crate::eval::metrics::SweepScore {
            success_under_prior: 0.125,
            uniform_share: 0.031,
            best_possible: 0.8,
        });
        let t = format_table(&[with, row("TAX-Pose", None)]);
        let lines: Vec<&str> = t.lines().collect();
        assert!(
            lines[0].ends_with("sweep: prior  uniform  any latent"),
            "{t}"
        );
        assert!(lines[2].ends_with("0.125    0.031        0.80"), "{t}");
        assert!(lines[3].ends_with("-        -           -"), "{t}");
    }

    #[test]
    fn missing_errors_print_as_dash() {
        let mut r = row("m", None);
        r.rotation_error_deg_mean = f64::NAN;
        assert!(format_table(&[r]).lines().nth(2).unwrap().contains(" - "));
    }
}
