//! Harmonic-compliance verdict of the line current: the one owner of the
//! limits and the verdict (`vsc sim` and `vsc log` both call [`verdict`]).
//!
//! Two standards, per harmonic order with the margin left:
//!
//! - **IEC 61000-3-2 class A** (edition 5.0, 2018, + A1:2020; its Table 1
//!   class A column is unchanged since edition 3, 2005), maximum
//!   permissible harmonic current in amperes rms, for equipment up to 16 A
//!   per phase on a 230 V supply. Odd: 3rd 2.30, 5th 1.14, 7th 0.77, 9th
//!   0.40, 11th 0.33, 13th 0.21, 15th-39th 0.15 x 15/n. Even: 2nd 1.08,
//!   4th 0.43, 6th 0.30, 8th-40th 0.23 x 8/n.
//! - **IEEE 519** current distortion limits (Table 2, systems rated 120 V
//!   through 69 kV), in percent of the maximum demand current I_L, by the
//!   short-circuit ratio I_SC/I_L at the PCC ([`ScRatio`]). Odd orders:
//!
//!   | I_SC/I_L | 3 <= h < 11 | 11 <= h < 17 | 17 <= h < 23 | 23 <= h < 35 | 35 <= h <= 50 | TDD |
//!   |---|---|---|---|---|---|---|
//!   | < 20 | 4.0 | 2.0 | 1.5 | 0.6 | 0.3 | 5.0 |
//!   | 20 < 50 | 7.0 | 3.5 | 2.5 | 1.0 | 0.5 | 8.0 |
//!   | 50 < 100 | 10.0 | 4.5 | 4.0 | 1.5 | 0.7 | 12.0 |
//!   | 100 < 1000 | 12.0 | 5.5 | 5.0 | 2.0 | 1.0 | 15.0 |
//!   | > 1000 | 15.0 | 7.0 | 6.0 | 2.5 | 1.4 | 20.0 |
//!
//!   Even orders: IEEE 519-2014 limits them to 25 % of the odd limits of
//!   their range; IEEE 519-2022 raised that to 50 % for h <= 6 and 100 %
//!   for h > 6 ([`IeeeEdition`]). The 2nd harmonic takes the first
//!   column's limit (the table's `h < 11` range). The default is the 2022
//!   edition and the `< 20` row, the strictest, which the standard applies
//!   to all power-generation equipment whatever its I_SC/I_L (a
//!   grid-connected VSC can feed the grid).
//!
//! What is assumed and stated in the verdict: the harmonics come from the
//! caller's window (the simulation's steady-state window at full load, a
//! recording's last second in Running), not from IEC 61000-4-7's 200 ms
//! groups over a 2.5 min observation; I_L is the fundamental rms of that
//! window unless given ([`ComplianceOptions::demand_current_a`]); orders
//! above the analysis' highest (40) are not checked, and the verdict says
//! which orders were.

use serde::Serialize;

/// Highest order IEC 61000-3-2 limits.
pub const IEC_MAX_ORDER: usize = 40;

/// Highest order IEEE 519 limits.
pub const IEEE_MAX_ORDER: usize = 50;

/// The edition of IEEE 519 whose even-harmonic rule applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum IeeeEdition {
    /// IEEE Std 519-2014: even orders at 25 % of the odd limits.
    #[serde(rename = "IEEE 519-2014")]
    Y2014,
    /// IEEE Std 519-2022: even orders at 50 % (h <= 6) or 100 % (h > 6).
    #[serde(rename = "IEEE 519-2022")]
    Y2022,
}

impl IeeeEdition {
    /// The edition of a year (2014 or 2022).
    pub fn from_year(year: u32) -> Option<Self> {
        match year {
            2014 => Some(Self::Y2014),
            2022 => Some(Self::Y2022),
            _ => None,
        }
    }

    /// Name with the year.
    pub fn name(self) -> &'static str {
        match self {
            Self::Y2014 => "IEEE 519-2014",
            Self::Y2022 => "IEEE 519-2022",
        }
    }
}

/// The I_SC/I_L row of IEEE 519's Table 2.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum ScRatio {
    /// I_SC/I_L < 20 (and all power-generation equipment).
    #[serde(rename = "<20")]
    Below20,
    /// 20 < I_SC/I_L < 50.
    #[serde(rename = "20-50")]
    From20To50,
    /// 50 < I_SC/I_L < 100.
    #[serde(rename = "50-100")]
    From50To100,
    /// 100 < I_SC/I_L < 1000.
    #[serde(rename = "100-1000")]
    From100To1000,
    /// I_SC/I_L > 1000.
    #[serde(rename = ">1000")]
    Above1000,
}

impl ScRatio {
    /// The accepted names, for errors.
    pub const NAMES: &'static str = "\"<20\", \"20-50\", \"50-100\", \"100-1000\" or \">1000\"";

    /// The row of a name as [`ScRatio::NAMES`] lists them.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "<20" => Some(Self::Below20),
            "20-50" => Some(Self::From20To50),
            "50-100" => Some(Self::From50To100),
            "100-1000" => Some(Self::From100To1000),
            ">1000" => Some(Self::Above1000),
            _ => None,
        }
    }

    /// Odd-order limits by range (3-11, 11-17, 17-23, 23-35, 35-50) and
    /// the TDD limit, percent of I_L.
    fn row(self) -> ([f64; 5], f64) {
        match self {
            Self::Below20 => ([4.0, 2.0, 1.5, 0.6, 0.3], 5.0),
            Self::From20To50 => ([7.0, 3.5, 2.5, 1.0, 0.5], 8.0),
            Self::From50To100 => ([10.0, 4.5, 4.0, 1.5, 0.7], 12.0),
            Self::From100To1000 => ([12.0, 5.5, 5.0, 2.0, 1.0], 15.0),
            Self::Above1000 => ([15.0, 7.0, 6.0, 2.5, 1.4], 20.0),
        }
    }
}

/// How the verdict is made.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ComplianceOptions {
    /// IEEE 519 edition.
    pub ieee_edition: IeeeEdition,
    /// IEEE 519 Table 2 row.
    pub sc_ratio: ScRatio,
    /// Maximum demand current I_L \[A rms\]; `None`: the fundamental rms of
    /// the analysed window.
    pub demand_current_a: Option<f64>,
}

impl Default for ComplianceOptions {
    fn default() -> Self {
        Self {
            ieee_edition: IeeeEdition::Y2022,
            sc_ratio: ScRatio::Below20,
            demand_current_a: None,
        }
    }
}

/// IEC 61000-3-2 class A limit of order `n` \[A rms\]; `None` outside 2..=40.
pub fn iec_class_a_limit_a(n: usize) -> Option<f64> {
    let nf = n as f64;
    match n {
        2 => Some(1.08),
        3 => Some(2.30),
        4 => Some(0.43),
        5 => Some(1.14),
        6 => Some(0.30),
        7 => Some(0.77),
        9 => Some(0.40),
        11 => Some(0.33),
        13 => Some(0.21),
        15..=39 if !n.is_multiple_of(2) => Some(0.15 * 15.0 / nf),
        8..=40 if n.is_multiple_of(2) => Some(0.23 * 8.0 / nf),
        _ => None,
    }
}

/// IEEE 519 limit of order `n` \[% of I_L\]; `None` outside 2..=50.
pub fn ieee_limit_percent(edition: IeeeEdition, row: ScRatio, n: usize) -> Option<f64> {
    if !(2..=IEEE_MAX_ORDER).contains(&n) {
        return None;
    }
    let (odd, _) = row.row();
    let base = match n {
        ..11 => odd[0],
        11..17 => odd[1],
        17..23 => odd[2],
        23..35 => odd[3],
        _ => odd[4],
    };
    if !n.is_multiple_of(2) {
        return Some(base);
    }
    let factor = match (edition, n) {
        (IeeeEdition::Y2014, _) => 0.25,
        (IeeeEdition::Y2022, ..=6) => 0.5,
        (IeeeEdition::Y2022, _) => 1.0,
    };
    Some(base * factor)
}

/// IEEE 519 TDD limit \[% of I_L\].
pub fn ieee_tdd_limit_percent(row: ScRatio) -> f64 {
    row.row().1
}

/// One harmonic order against one limit.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OrderCheck {
    /// Harmonic order.
    pub order: usize,
    /// The measured value (A rms for IEC, % of I_L for IEEE).
    pub value: f64,
    /// The limit, same unit.
    pub limit: f64,
    /// `limit - value` (negative: exceeded).
    pub margin: f64,
    /// `value <= limit`.
    pub pass: bool,
}

/// The verdict of one standard.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StandardVerdict {
    /// Standard and edition (and for IEEE the row).
    pub standard: String,
    /// Unit of `value`, `limit`, `margin`.
    pub unit: &'static str,
    /// Every order is within its limit (and for IEEE the TDD too).
    pub pass: bool,
    /// The order with the smallest margin relative to its limit.
    pub worst_order: usize,
    /// Its margin as a fraction of its limit (1: nothing, < 0: exceeded).
    pub worst_margin_fraction: f64,
    /// Orders checked, lowest and highest.
    pub orders_checked: [usize; 2],
    /// One entry per order checked.
    pub orders: Vec<OrderCheck>,
    /// IEEE only: total demand distortion against its limit.
    pub tdd: Option<OrderCheck>,
}

/// The verdict of both standards.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Compliance {
    /// Both pass.
    pub pass: bool,
    /// I_L used by IEEE 519 \[A rms\].
    pub demand_current_a: f64,
    /// Fundamental of the window \[A rms\].
    pub fundamental_rms_a: f64,
    /// IEC 61000-3-2 class A.
    pub iec_61000_3_2_class_a: StandardVerdict,
    /// IEEE 519.
    pub ieee_519: StandardVerdict,
    /// The assumptions of this verdict (window, I_L).
    pub basis: &'static str,
}

fn standard(
    name: String,
    unit: &'static str,
    orders: Vec<OrderCheck>,
    tdd: Option<OrderCheck>,
) -> StandardVerdict {
    let mut worst = (0usize, f64::INFINITY);
    for o in orders.iter().chain(tdd.iter()) {
        let f = o.margin / o.limit;
        if f < worst.1 {
            worst = (o.order, f);
        }
    }
    StandardVerdict {
        standard: name,
        unit,
        pass: orders.iter().chain(tdd.iter()).all(|o| o.pass),
        worst_order: worst.0,
        worst_margin_fraction: worst.1,
        orders_checked: [
            orders.first().map_or(0, |o| o.order),
            orders.last().map_or(0, |o| o.order),
        ],
        orders,
        tdd,
    }
}

fn check(order: usize, value: f64, limit: f64) -> OrderCheck {
    OrderCheck {
        order,
        value,
        limit,
        margin: limit - value,
        // A NaN measurement never passes.
        pass: value <= limit,
    }
}

/// The verdict for a line current whose harmonic `h` has `rms_a[h]` amperes
/// rms (index = order; `rms_a[1]` the fundamental; orders beyond the slice
/// are not checked).
pub fn verdict(rms_a: &[f64], opts: &ComplianceOptions) -> Compliance {
    let i1 = rms_a.get(1).copied().unwrap_or(f64::NAN);
    let il = opts.demand_current_a.unwrap_or(i1);
    let top = rms_a.len().saturating_sub(1);
    let iec: Vec<OrderCheck> = (2..=top.min(IEC_MAX_ORDER))
        .filter_map(|n| iec_class_a_limit_a(n).map(|l| check(n, rms_a[n], l)))
        .collect();
    let (edition, row) = (opts.ieee_edition, opts.sc_ratio);
    let ieee: Vec<OrderCheck> = (2..=top.min(IEEE_MAX_ORDER))
        .filter_map(|n| {
            ieee_limit_percent(edition, row, n).map(|l| check(n, 100.0 * rms_a[n] / il, l))
        })
        .collect();
    let distortion = (2..=top.min(IEEE_MAX_ORDER))
        .map(|n| rms_a[n] * rms_a[n])
        .sum::<f64>()
        .sqrt();
    // TDD is reported as order 0.
    let tdd = check(0, 100.0 * distortion / il, ieee_tdd_limit_percent(row));
    let row_name = match row {
        ScRatio::Below20 => "<20",
        ScRatio::From20To50 => "20-50",
        ScRatio::From50To100 => "50-100",
        ScRatio::From100To1000 => "100-1000",
        ScRatio::Above1000 => ">1000",
    };
    let iec = standard(
        "IEC 61000-3-2:2018+A1:2020 class A".into(),
        "A rms",
        iec,
        None,
    );
    let ieee = standard(
        format!("{} Table 2, I_SC/I_L {row_name}", edition.name()),
        "% of I_L",
        ieee,
        Some(tdd),
    );
    Compliance {
        pass: iec.pass && ieee.pass,
        demand_current_a: il,
        fundamental_rms_a: i1,
        iec_61000_3_2_class_a: iec,
        ieee_519: ieee,
        basis: "harmonics of the analysed steady-state window (not IEC 61000-4-7's 2.5 min observation); I_L = the window's fundamental unless given",
    }
}

/// [`verdict`] from percentages of the fundamental's peak (`percent[h]`,
/// index = order, as [`vsc_control::spectrum::Spectrum`] holds them) and that
/// peak \[A\].
pub fn verdict_from_percent(
    percent: &[f64],
    fundamental_peak_a: f64,
    opts: &ComplianceOptions,
) -> Compliance {
    let i1 = fundamental_peak_a / core::f64::consts::SQRT_2;
    let rms: Vec<f64> = percent
        .iter()
        .enumerate()
        .map(|(h, p)| if h == 1 { i1 } else { p / 100.0 * i1 })
        .collect();
    verdict(&rms, opts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iec_table_values() {
        let expect = [
            (2, 1.08),
            (3, 2.30),
            (4, 0.43),
            (5, 1.14),
            (6, 0.30),
            (7, 0.77),
            (8, 0.23),
            (9, 0.40),
            (10, 0.184),
            (11, 0.33),
            (13, 0.21),
            (15, 0.15),
            (21, 0.107_142_857),
            (39, 0.057_692_307),
            (40, 0.046),
        ];
        for (n, l) in expect {
            let got = iec_class_a_limit_a(n).unwrap();
            assert!((got - l).abs() < 1e-8, "{n}: {got}");
        }
        assert_eq!(iec_class_a_limit_a(1), None);
        assert_eq!(iec_class_a_limit_a(41), None);
    }

    #[test]
    fn ieee_even_rule_by_edition() {
        use IeeeEdition::*;
        use ScRatio::*;
        assert_eq!(ieee_limit_percent(Y2014, Below20, 3), Some(4.0));
        assert_eq!(ieee_limit_percent(Y2014, Below20, 11), Some(2.0));
        assert_eq!(ieee_limit_percent(Y2014, Below20, 35), Some(0.3));
        assert_eq!(ieee_limit_percent(Y2014, Below20, 2), Some(1.0));
        assert_eq!(ieee_limit_percent(Y2014, Below20, 12), Some(0.5));
        assert_eq!(ieee_limit_percent(Y2022, Below20, 2), Some(2.0));
        assert_eq!(ieee_limit_percent(Y2022, Below20, 6), Some(2.0));
        assert_eq!(ieee_limit_percent(Y2022, Below20, 8), Some(4.0));
        assert_eq!(ieee_limit_percent(Y2022, Above1000, 24), Some(2.5));
        assert_eq!(ieee_limit_percent(Y2022, From100To1000, 50), Some(1.0));
        assert_eq!(ieee_limit_percent(Y2022, Below20, 51), None);
        assert_eq!(ieee_tdd_limit_percent(From20To50), 8.0);
    }

    /// A hand-computed case: 960 W at 230 V, I1 = 4.2 A rms, with 3.0 %
    /// I3 (0.126 A), 1.5 % I5 (0.063 A), 0.3 A of 2nd harmonic and 0.1 A of
    /// 13th (everything else 0).
    ///
    /// IEC class A: 3rd 0.126 <= 2.30 (margin 2.174 A), 2nd 0.3 <= 1.08,
    /// 13th 0.1 <= 0.21: pass; the worst relative margin is the 13th,
    /// (0.21 - 0.1) / 0.21 = 0.5238.
    /// IEEE 519-2022 <20, I_L = I1: 3rd 3.0 % <= 4.0, 5th 1.5 <= 4.0, 2nd
    /// 7.143 % > 2.0 (50 % of 4.0): fail at the 2nd, margin -5.143 pp; 13th
    /// 2.381 % > 2.0: fail; TDD sqrt(0.126^2 + 0.063^2 + 0.3^2 + 0.1^2) /
    /// 4.2 = 0.34619 / 4.2 = 8.2426 % > 5.0: fail.
    #[test]
    fn hand_computed_case() {
        let mut rms = vec![0.0; 41];
        rms[1] = 4.2;
        rms[2] = 0.3;
        rms[3] = 0.126;
        rms[5] = 0.063;
        rms[13] = 0.1;
        let c = verdict(&rms, &ComplianceOptions::default());
        let iec = &c.iec_61000_3_2_class_a;
        assert!(iec.pass);
        let o3 = iec.orders.iter().find(|o| o.order == 3).unwrap();
        assert!((o3.margin - 2.174).abs() < 1e-12);
        assert_eq!(iec.worst_order, 13);
        assert!((iec.worst_margin_fraction - 0.11 / 0.21).abs() < 1e-12);
        assert_eq!(iec.orders_checked, [2, 40]);
        let ieee = &c.ieee_519;
        assert!(!ieee.pass && !c.pass);
        let o2 = ieee.orders.iter().find(|o| o.order == 2).unwrap();
        assert!((o2.value - 7.142_857_142_857).abs() < 1e-9, "{o2:?}");
        assert!((o2.margin + 5.142_857_142_857).abs() < 1e-9);
        assert!(!o2.pass);
        let o3 = ieee.orders.iter().find(|o| o.order == 3).unwrap();
        assert!(o3.pass && (o3.value - 3.0).abs() < 1e-12);
        let o13 = ieee.orders.iter().find(|o| o.order == 13).unwrap();
        assert!(!o13.pass && (o13.value - 2.380_952_380_952).abs() < 1e-9);
        let tdd = ieee.tdd.as_ref().unwrap();
        let want = (0.126f64.powi(2) + 0.063f64.powi(2) + 0.09 + 0.01).sqrt() / 4.2 * 100.0;
        assert!((tdd.value - want).abs() < 1e-12 && (want - 8.2426).abs() < 1e-3);
        assert!(!tdd.pass);
        // The 2nd is the worst: -5.143 / 2.0.
        assert_eq!(ieee.worst_order, 2);
        // With the 2014 edition the 2nd's limit is 1.0 %, and a 10 A
        // demand current (I_SC/I_L < 20) brings the 2nd to 3 %.
        let c14 = verdict(
            &rms,
            &ComplianceOptions {
                ieee_edition: IeeeEdition::Y2014,
                sc_ratio: ScRatio::Below20,
                demand_current_a: Some(10.0),
            },
        );
        let o2 = c14.ieee_519.orders.iter().find(|o| o.order == 2).unwrap();
        assert_eq!(o2.limit, 1.0);
        assert!((o2.value - 3.0).abs() < 1e-12);
        assert!(c14.ieee_519.standard.contains("2014"));
    }

    #[test]
    fn percent_input_matches_rms_input() {
        let mut pct = vec![0.0; 41];
        pct[1] = 100.0;
        pct[3] = 2.0;
        let c = verdict_from_percent(&pct, 5.94, &ComplianceOptions::default());
        let i1 = 5.94 / core::f64::consts::SQRT_2;
        assert!((c.fundamental_rms_a - i1).abs() < 1e-12);
        let o3 = &c.iec_61000_3_2_class_a.orders[1];
        assert_eq!(o3.order, 3);
        assert!((o3.value - 0.02 * i1).abs() < 1e-12);
        assert!(c.pass);
    }

    #[test]
    fn nan_never_passes() {
        let mut rms = vec![0.0; 41];
        rms[1] = 4.0;
        rms[3] = f64::NAN;
        let c = verdict(&rms, &ComplianceOptions::default());
        assert!(!c.pass);
    }
}
