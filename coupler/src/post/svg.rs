//! Minimal SVG charts (line and scatter series on linear or log axes) for the analysis
//! outputs, so that a run's statistics can be looked at without other tools.

/// One series of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Draw as a line (else as markers).
    pub line: bool,
    pub color: &'static str,
}

#[derive(Debug, Clone)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub log_y: bool,
    pub series: Vec<Series>,
}

const W: f64 = 640.0;
const H: f64 = 440.0;
const L: f64 = 70.0;
const R: f64 = 45.0;
const T: f64 = 40.0;
const B: f64 = 55.0;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Axis ticks inside [lo, hi] (in the mapped coordinate: log10 of the value on a log axis)
/// with their labels (SVG text). Log axes: every decade, labelled 10ⁿ, and 2 and 5 times
/// each when the range spans less than two decades; linear axes: steps of 1, 2 or 5 × 10ⁿ,
/// four to ten of them.
pub fn ticks(lo: f64, hi: f64, log: bool) -> Vec<(f64, String)> {
    if !(lo.is_finite() && hi.is_finite() && hi > lo) {
        return Vec::new();
    }
    if log {
        let mut out = Vec::new();
        let fine = hi - lo < 2.0;
        for e in lo.floor() as i32..=hi.ceil() as i32 {
            for m in if fine { &[1.0, 2.0, 5.0][..] } else { &[1.0][..] } {
                let v = e as f64 + f64::log10(*m);
                if v >= lo - 1e-9 && v <= hi + 1e-9 {
                    let label = if *m == 1.0 {
                        format!("10<tspan dy=\"-6\" font-size=\"9\">{e}</tspan>")
                    } else {
                        format!("{}", m * 10f64.powi(e))
                    };
                    out.push((v, label));
                }
            }
        }
        return out;
    }
    let raw = (hi - lo) / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| (hi - lo) / s <= 10.0).unwrap_or(10.0 * mag);
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last)
        .map(|k| {
            let v = k as f64 * step;
            let v = if v.abs() < 1e-9 * step { 0.0 } else { v };
            (v, format!("{v:.decimals$}"))
        })
        .collect()
}

impl Chart {
    fn map(&self, v: f64, log: bool) -> Option<f64> {
        if log { (v > 0.0).then(|| v.log10()) } else { v.is_finite().then_some(v) }
    }

    /// The chart as an SVG document.
    pub fn to_svg(&self) -> String {
        let pts: Vec<(f64, f64)> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter_map(|&(x, y)| Some((self.map(x, self.log_x)?, self.map(y, self.log_y)?)))
            .collect();
        let range = |f: fn(&(f64, f64)) -> f64| {
            let lo = pts.iter().map(f).fold(f64::INFINITY, f64::min);
            let hi = pts.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
            if !lo.is_finite() {
                (0.0, 1.0)
            } else if hi - lo < 1e-12 {
                (lo - 0.5, hi + 0.5)
            } else {
                (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
            }
        };
        let (x0, x1) = range(|p| p.0);
        let (y0, y1) = range(|p| p.1);
        let sx = |x: f64| L + (x - x0) / (x1 - x0) * (W - L - R);
        let sy = |y: f64| H - B - (y - y0) / (y1 - y0) * (H - T - B);
        let mut s = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" font-family=\"sans-serif\" font-size=\"12\">\n\
             <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
             <text x=\"{}\" y=\"22\" text-anchor=\"middle\" font-size=\"15\">{}</text>\n\
             <rect x=\"{L}\" y=\"{T}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"black\"/>\n",
            W / 2.0,
            esc(&self.title),
            W - L - R,
            H - T - B
        );
        for (v, label) in ticks(x0, x1, self.log_x) {
            let x = sx(v);
            s += &format!(
                "<line x1=\"{x:.1}\" y1=\"{T}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"#ddd\"/>\n\
                 <line x1=\"{x:.1}\" y1=\"{:.1}\" x2=\"{x:.1}\" y2=\"{:.1}\" stroke=\"black\"/>\n\
                 <text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{label}</text>\n",
                H - B,
                H - B,
                H - B + 5.0,
                H - B + 18.0,
            );
        }
        for (v, label) in ticks(y0, y1, self.log_y) {
            let y = sy(v);
            s += &format!(
                "<line x1=\"{L}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"#ddd\"/>\n\
                 <line x1=\"{:.1}\" y1=\"{y:.1}\" x2=\"{L}\" y2=\"{y:.1}\" stroke=\"black\"/>\n\
                 <text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{label}</text>\n",
                W - R,
                L - 5.0,
                L - 8.0,
                y + 4.0,
            );
        }
        s += &format!(
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n<text x=\"16\" y=\"{}\" text-anchor=\"middle\" transform=\"rotate(-90 16 {})\">{}</text>\n",
            (L + W - R) / 2.0,
            H - 12.0,
            esc(&self.x_label),
            (T + H - B) / 2.0,
            (T + H - B) / 2.0,
            esc(&self.y_label)
        );
        for (i, ser) in self.series.iter().enumerate() {
            let p: Vec<(f64, f64)> = ser
                .points
                .iter()
                .filter_map(|&(x, y)| Some((sx(self.map(x, self.log_x)?), sy(self.map(y, self.log_y)?))))
                .collect();
            if ser.line {
                let d: Vec<String> = p.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
                s += &format!(
                    "<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"2\" points=\"{}\"/>\n",
                    ser.color,
                    d.join(" ")
                );
            } else {
                for (x, y) in &p {
                    s += &format!("<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"3\" fill=\"{}\"/>\n", ser.color);
                }
            }
            let ly = T + 16.0 + 16.0 * i as f64;
            s += &format!(
                "<rect x=\"{}\" y=\"{}\" width=\"12\" height=\"4\" fill=\"{}\"/><text x=\"{}\" y=\"{}\">{}</text>\n",
                L + 10.0,
                ly - 6.0,
                ser.color,
                L + 28.0,
                ly,
                esc(&ser.label)
            );
        }
        s + "</svg>\n"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_axes_have_decades_and_linear_axes_round_steps() {
        // the range of a flux plot that used to be labelled 7.52e-4, 3.61e-3, 1.73e-2
        let t = ticks(7.52e-4f64.log10(), 1.73e-2f64.log10(), true);
        let values: Vec<f64> = t.iter().map(|(v, _)| 10f64.powf(*v)).collect();
        let want = [1e-3, 2e-3, 5e-3, 1e-2];
        assert_eq!(values.len(), want.len(), "{t:?}");
        assert!(values.iter().zip(want).all(|(a, b)| (a / b - 1.0).abs() < 1e-9), "{values:?}");
        assert!(t[0].1.starts_with("10<tspan") && t[0].1.contains(">-3<"), "{}", t[0].1);
        assert_eq!(t[1].1, "0.002");
        // four decades: the decades alone
        assert_eq!(ticks(-4.3, -0.2, true).len(), 4);
        let lin: Vec<String> = ticks(-0.06, 1.26, false).into_iter().map(|t| t.1).collect();
        assert_eq!(lin, ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0", "1.2"]);
        let lin: Vec<String> = ticks(0.0713, 0.0821, false).into_iter().map(|t| t.1).collect();
        assert_eq!(lin, ["0.072", "0.074", "0.076", "0.078", "0.080", "0.082"]);
        assert!(ticks(1.0, 1.0, false).is_empty());
    }
}
