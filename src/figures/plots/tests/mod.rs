//! Tests of the plots as a whole: fixtures shared by the figure tests, and a checker of the
//! SVG they produce.

mod figures;
mod robustness;

use super::chart::xml_escape;
use super::*;

/// How often `tag` (e.g. `"<circle"`) occurs in `svg`.
fn count(svg: &str, tag: &str) -> usize {
    svg.matches(tag).count()
}

/// The first three series colours as plotters writes them.
const BLUE: &str = "#0072B2";
const VERMILLION: &str = "#D55E00";
const GREEN: &str = "#009E73";

/// How many `<tag …>` elements of `svg` are stroked or filled in `colour` (axes, ticks and
/// grid are black or grey, so this counts one series' marks and legend glyph).
fn count_in(svg: &str, tag: &str, colour: &str) -> usize {
    let quoted = format!("\"{colour}\"");
    svg.split(&format!("<{tag} "))
        .skip(1)
        .filter(|s| s[..s.find('>').unwrap_or(s.len())].contains(&quoted))
        .count()
}

/// Attributes that hold coordinates or lengths (plotters writes polylines as `points`).
const NUMERIC_ATTRS: [&str; 11] = [
    "x", "y", "cx", "cy", "r", "x1", "x2", "y1", "y2", "width", "height",
];

/// Asserts that `svg` is one well-formed `<svg>` element (every tag closed in order), with a
/// `<title>`, every numeric attribute and `points` list finite, and each of `texts` present
/// (XML-escaped) somewhere.
fn assert_svg(svg: &str, texts: &[&str]) {
    assert!(
        svg.starts_with("<svg"),
        "not an svg: {}",
        &svg[..svg.len().min(80)]
    );
    assert!(svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("<title>"));
    check_tags(svg);
    for t in texts {
        assert!(svg.contains(&xml_escape(t)), "missing text {t:?}");
    }
}

/// Tag balance and finite coordinates, by a scan over `<…>` (enough for what plotters writes:
/// no comments, CDATA or `>` inside attribute values).
fn check_tags(svg: &str) {
    let mut open: Vec<&str> = Vec::new();
    let mut rest = svg;
    while let Some(start) = rest.find('<') {
        let end = start + rest[start..].find('>').expect("unclosed tag");
        let tag = &rest[start + 1..end];
        rest = &rest[end + 1..];
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(open.pop(), Some(name.trim()), "mismatched </{name}>");
            continue;
        }
        let name = tag.split_whitespace().next().expect("empty tag");
        check_numbers(name, tag);
        if !tag.ends_with('/') {
            open.push(name);
        }
    }
    assert!(open.is_empty(), "unclosed elements {open:?}");
}

/// Every numeric attribute of one tag parses to a finite number.
fn check_numbers(name: &str, tag: &str) {
    for attr in tag.split('"').collect::<Vec<_>>().chunks(2) {
        let [key, value] = attr else { continue };
        let key = key
            .trim_end_matches('=')
            .split_whitespace()
            .last()
            .unwrap_or_default();
        let numbers: Vec<&str> = if key == "points" {
            value.split([' ', ',']).filter(|s| !s.is_empty()).collect()
        } else if NUMERIC_ATTRS.contains(&key) {
            vec![value]
        } else {
            continue;
        };
        for n in numbers {
            let v: f64 = n
                .parse()
                .unwrap_or_else(|_| panic!("<{name} {key}=\"{value}\">: not a number"));
            assert!(v.is_finite(), "<{name} {key}=\"{value}\">");
        }
    }
}

/// The value of attribute `key` in one tag's text (`x="…"`), as a number.
fn attr(tag: &str, key: &str) -> Option<f64> {
    let start = tag.find(&format!(" {key}=\""))? + key.len() + 3;
    tag[start..].split('"').next()?.parse().ok()
}

/// The tags `<name …>` of `svg` (the text between `<name ` and `>`).
fn tags<'a>(svg: &'a str, name: &str) -> Vec<&'a str> {
    svg.split(&format!("<{name} "))
        .skip(1)
        .map(|s| &s[..s.find('>').unwrap_or(s.len())])
        .collect()
}

/// The legend box `(top, bottom)` in drawing units: the rectangle with the legend's border
/// colour.
fn legend_box(svg: &str) -> Option<(f64, f64)> {
    let tag = tags(svg, "rect")
        .into_iter()
        .find(|t| t.contains("\"#AAAAAA\""))?;
    let (y, h) = (attr(tag, "y")?, attr(tag, "height")?);
    Some((y, y + h))
}

/// The `points` of a `<polygon>` or `<polyline>` tag.
fn points(tag: &str) -> Vec<(f64, f64)> {
    let Some(start) = tag.find("points=\"") else {
        return Vec::new();
    };
    tag[start + 8..]
        .split('"')
        .next()
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|p| {
            let (x, y) = p.split_once(',')?;
            Some((x.parse().ok()?, y.parse().ok()?))
        })
        .collect()
}

/// The area a polygon encloses (shoelace formula), in square drawing units.
fn polygon_area(pts: &[(f64, f64)]) -> f64 {
    let n = pts.len();
    (0..n)
        .map(|i| {
            let (a, b) = (pts[i], pts[(i + 1) % n]);
            a.0 * b.1 - b.0 * a.1
        })
        .sum::<f64>()
        .abs()
        / 2.0
}

/// The texts of the `<text>` elements of `svg`, in order.
fn texts(svg: &str) -> Vec<&str> {
    svg.split("<text")
        .skip(1)
        .filter_map(|s| {
            let body = &s[s.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim())
        })
        .collect()
}

/// Deterministic pseudo-random numbers in [-1, 1).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// A Coulomb-damped pendulum: amplitude falls linearly, period 1.8 s.
fn trace(n: usize, dur_s: f64) -> (Vec<f64>, Vec<f64>, Vec<(f64, f64)>) {
    let period = 1.8;
    let w = 2.0 * std::f64::consts::PI / period;
    let amp = |t: f64| (0.6 - 0.018 * t).max(0.0);
    let mut rng = Lcg(7);
    let t: Vec<f64> = (0..n).map(|i| i as f64 * dur_s / n as f64).collect();
    let a: Vec<f64> = t
        .iter()
        .map(|&t| amp(t) * (w * t).cos() + 2e-4 * rng.next())
        .collect();
    let tps = (0..)
        .map(|k| k as f64 * period / 2.0)
        .take_while(|&tk| tk < dur_s && amp(tk) > 0.01)
        .map(|tk| (tk, amp(tk) * (w * tk).cos()))
        .collect();
    (t, a, tps)
}

/// Half-swings of [`trace`] with a known `Cr1 + ℓ2 / d` and its fit.
fn swings() -> (Vec<SwingPoint>, CrCurve) {
    let (_, _, tps) = trace(2000, 30.0);
    let mut rng = Lcg(3);
    let (cr1, l2) = (0.0061, 0.0009);
    let sw = tps
        .windows(2)
        .map(|w| {
            let d = 0.52 * (w[0].1 - w[1].1).abs();
            SwingPoint {
                length_m: d,
                apparent_cr: cr1 + l2 / d + 1.5e-4 * rng.next(),
            }
        })
        .collect();
    let (s1, s2) = (4e-5, 3e-5);
    let fit = CrCurve {
        cr1,
        l2_m: l2,
        var_cr1: s1 * s1,
        var_l2_m2: s2 * s2,
        cov_cr1_l2_m: -0.95 * s1 * s2,
        t_95: 2.05,
    };
    (sw, fit)
}

/// The labels of the three coast-down runs.
const RUNS: [(&str, f64); 3] = [
    ("run 1: cold, 40 kN", 1.0),
    ("run 2: warm, 40 kN", 0.85),
    ("run 3: skim, 1 kN", 0.35),
];

/// Three coast-downs from 120 to 20 km/h under a quadratic road load.
fn speed_runs() -> Vec<SpeedRun> {
    let mut rng = Lcg(11);
    RUNS.iter()
        .map(|&(label, k)| {
            let m_eq = 600.0;
            let (mut v, dt) = (120.0 / 3.6, 0.1);
            let (mut t, mut ts, mut vs) = (0.0, vec![], vec![]);
            while v > 20.0 / 3.6 {
                ts.push(t);
                vs.push(v);
                let f = k * (180.0 + 1.5 * v + 0.08 * v * v) + 20.0;
                v -= f / m_eq * dt;
                t += dt;
            }
            let meas = vs.iter().map(|v| v + 0.05 * rng.next()).collect();
            SpeedRun {
                label: label.into(),
                time_s: ts,
                measured_speed_m_s: meas,
                fitted_speed_m_s: Some(vs),
            }
        })
        .collect()
}

/// The road loads of [`speed_runs`] with a band that is narrowest near 70 km/h.
fn force_curves() -> Vec<ForceCurve> {
    RUNS.iter()
        .map(|&(label, k)| {
            let v: Vec<f64> = (0..=60)
                .map(|i| 20.0 / 3.6 + i as f64 * (100.0 / 3.6) / 60.0)
                .collect();
            let f: Vec<f64> = v
                .iter()
                .map(|v| k * (180.0 + 1.5 * v + 0.08 * v * v) + 20.0)
                .collect();
            let h: Vec<f64> = v.iter().map(|v| 3.0 + 0.4 * (v - 19.0).abs()).collect();
            ForceCurve {
                label: label.into(),
                lo_n: f.iter().zip(&h).map(|(f, h)| f - h).collect(),
                hi_n: f.iter().zip(&h).map(|(f, h)| f + h).collect(),
                speed_m_s: v,
                force_n: f,
            }
        })
        .collect()
}

/// Three methods, nine results each, every 55 days from 2024-01-01.
fn history_series() -> Vec<HistorySeries> {
    let mut rng = Lcg(5);
    let t0 = 1_704_067_200.0; // 2024-01-01
    [
        ("pendulum", 6.1, 0.12),
        ("drum ISO 28580", 6.5, 0.08),
        ("external (lab B)", 6.35, 0.2),
    ]
    .iter()
    .enumerate()
    .map(|(j, &(label, base, half))| HistorySeries {
        label: label.into(),
        surface: [Surface::Flat, Surface::Drum, Surface::Other][j],
        points: (0..9)
            .map(|i| {
                let v = base + 0.1 * rng.next() + 0.01 * i as f64;
                HistoryPoint {
                    time_unix_s: t0 + (i as f64 * 55.0 + j as f64 * 9.0) * 86_400.0,
                    value_n_per_kn: v,
                    lo_n_per_kn: v - half,
                    hi_n_per_kn: v + half,
                }
            })
            .collect(),
    })
    .collect()
}

/// One series with a result at each of `times` (unix seconds).
fn series_at(label: &str, times: &[f64]) -> HistorySeries {
    HistorySeries {
        label: label.into(),
        surface: Surface::Flat,
        points: times
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                let v = 6.2 + 0.05 * i as f64;
                HistoryPoint {
                    time_unix_s: t,
                    value_n_per_kn: v,
                    lo_n_per_kn: v - 0.2,
                    hi_n_per_kn: v + 0.2,
                }
            })
            .collect(),
    }
}
