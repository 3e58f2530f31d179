//! The rendering of `vsc mon`: draws a [`Model`] into a ratatui frame and
//! maps keys to [`View`] changes. Thin on purpose: every figure shown is
//! computed by the model; this only lays it out.
//!
//! Layout: with `--all`, a table of the rigs (the selected one highlighted)
//! on top; then the selected rig's header line (state, faults, v_o, grid
//! frequency, batch rate, lost batches), the v_o chart (last 10 s) beside the
//! i_s chart (last two grid cycles), and the harmonics, deadline statistics
//! and event log side by side; a key help line at the bottom.

use ratatui::Frame;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Paragraph, Row, Table};

use super::model::{Model, Rig};
use vsc_proto::DaemonState;

/// What the user looks at.
#[derive(Clone, Debug, Default)]
pub struct View {
    /// Show the table of every rig (`--all`).
    pub all: bool,
    /// The rig whose detail is shown: with `--rig`, that id; with `--all`,
    /// the selected one (None: the first).
    pub selected: Option<String>,
    /// What the monitor listens to, for the empty screen and the title.
    pub source: String,
    /// The feed ended (the session closed).
    pub closed: bool,
    /// Messages the client dropped because the monitor lagged.
    pub client_dropped: u64,
}

impl View {
    /// The rig shown in detail.
    pub fn current<'m>(&self, model: &'m Model) -> Option<&'m Rig> {
        match &self.selected {
            Some(id) => model.rigs.get(id),
            None => model.rigs.values().next(),
        }
    }

    /// Handles a key; true to quit. Up/Down, `k`/`j`, Tab/BackTab select
    /// the previous/next rig (with `--all`); `q`, Esc, Ctrl-C quit.
    pub fn key(&mut self, k: KeyEvent, model: &Model) -> bool {
        if k.kind != KeyEventKind::Press {
            return false;
        }
        match k.code {
            KeyCode::Char('q') | KeyCode::Esc => return true,
            KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => return true,
            KeyCode::Down | KeyCode::Char('j') | KeyCode::Tab => self.step(model, 1),
            KeyCode::Up | KeyCode::Char('k') | KeyCode::BackTab => self.step(model, -1),
            _ => {}
        }
        false
    }

    fn step(&mut self, model: &Model, by: isize) {
        if !self.all || model.rigs.is_empty() {
            return;
        }
        let ids: Vec<&str> = model.ids().collect();
        let at = self
            .current(model)
            .and_then(|r| ids.iter().position(|&i| i == r.id))
            .unwrap_or(0);
        let n = ids.len() as isize;
        let next = (at as isize + by).rem_euclid(n) as usize;
        self.selected = Some(ids[next].to_string());
    }
}

fn opt(v: Option<f64>, prec: usize) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.prec$}"))
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 * 1e-3)
}

fn faults_text(r: &Rig) -> String {
    if r.faults.is_empty() {
        "none".to_string()
    } else {
        r.faults.join(",")
    }
}

fn state_style(state: Option<DaemonState>) -> Style {
    match state {
        Some(DaemonState::Running) => Style::new().fg(Color::Green),
        Some(DaemonState::Fault) => Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
        Some(DaemonState::Ramp | DaemonState::WaitGrid) => Style::new().fg(Color::Yellow),
        _ => Style::new(),
    }
}

/// Draws the dashboard at `now_ns` (the model's clock).
pub fn draw(f: &mut Frame, model: &Model, view: &View, now_ns: u64) {
    let area = f.area();
    let table_h = if view.all {
        (model.rigs.len() as u16 + 3).min(10)
    } else {
        0
    };
    let [table, detail, help] = Layout::vertical([
        Constraint::Length(table_h),
        Constraint::Min(8),
        Constraint::Length(1),
    ])
    .areas(area);
    if view.all {
        rig_table(f, table, model, view, now_ns);
    }
    match view.current(model) {
        Some(r) => rig_detail(f, detail, r, now_ns),
        None => {
            let what = view.selected.as_deref().unwrap_or("any rig");
            let p = Paragraph::new(format!("waiting for {what} on {}", view.source))
                .block(Block::bordered().title(" vsc mon "));
            f.render_widget(p, detail);
        }
    }
    let mut help_text = if view.all {
        "q/Esc quit  Up/Down/Tab select rig".to_string()
    } else {
        "q/Esc quit".to_string()
    };
    if model.undecodable > 0 {
        help_text.push_str(&format!("  undecodable: {}", model.undecodable));
    }
    if view.client_dropped > 0 {
        help_text.push_str(&format!(
            "  dropped (monitor lagging): {}",
            view.client_dropped
        ));
    }
    if view.closed {
        help_text.push_str("  (feed closed)");
    }
    f.render_widget(
        Paragraph::new(help_text).style(Style::new().add_modifier(Modifier::DIM)),
        help,
    );
}

/// "gone" once the rig's liveliness token went, "stale" when it is silent,
/// else "live".
fn liveness(r: &Rig, now_ns: u64) -> &'static str {
    if r.alive == Some(false) {
        "gone"
    } else if r.is_stale(now_ns) {
        "stale"
    } else {
        "live"
    }
}

fn rig_table(f: &mut Frame, area: Rect, model: &Model, view: &View, now_ns: u64) {
    let current = view.current(model).map(|r| r.id.as_str());
    let rows = model.rigs.values().map(|r| {
        let mut row = Row::new(vec![
            r.id.clone(),
            r.state.map_or("-", DaemonState::label).to_string(),
            faults_text(r),
            opt(r.vo_mean(), 2),
            opt(r.i3_percent(), 3),
            opt(r.batch_rate(now_ns), 0),
            r.lost_batches.to_string(),
            liveness(r, now_ns).into(),
        ])
        .style(state_style(r.state));
        if Some(r.id.as_str()) == current {
            row = row.style(
                state_style(r.state)
                    .add_modifier(Modifier::REVERSED)
                    .add_modifier(Modifier::BOLD),
            );
        }
        row
    });
    let t = Table::new(
        rows,
        [
            Constraint::Min(10),
            Constraint::Length(10),
            Constraint::Min(12),
            Constraint::Length(9),
            Constraint::Length(7),
            Constraint::Length(8),
            Constraint::Length(6),
            Constraint::Length(6),
        ],
    )
    .header(
        Row::new(vec![
            "rig", "state", "faults", "v_o [V]", "%I3", "batch/s", "lost", "feed",
        ])
        .style(Style::new().add_modifier(Modifier::BOLD)),
    )
    .block(Block::bordered().title(format!(" rigs ({}) ", model.rigs.len())));
    f.render_widget(t, area);
}

fn rig_detail(f: &mut Frame, area: Rect, r: &Rig, now_ns: u64) {
    let [head, charts, bottom] = Layout::vertical([
        Constraint::Length(5),
        Constraint::Min(6),
        Constraint::Length(11),
    ])
    .areas(area);

    let head_line = Line::from(vec![
        Span::styled(r.id.clone(), Style::new().add_modifier(Modifier::BOLD)),
        Span::raw("  state "),
        Span::styled(
            r.state.map_or("-", DaemonState::label),
            state_style(r.state),
        ),
        Span::raw(format!("  faults {}", faults_text(r))),
        Span::raw(format!("  v_o {} V", opt(r.vo_mean(), 2))),
        Span::raw(format!("  f {} Hz", opt(r.f_hz, 2))),
        Span::raw(format!("  batch/s {}", opt(r.batch_rate(now_ns), 0))),
        Span::raw(format!(
            "  lost {} ({} samples)",
            r.lost_batches, r.lost_samples
        )),
        Span::raw(match liveness(r, now_ns) {
            "gone" => "  GONE",
            "stale" => "  STALE",
            _ => "",
        }),
    ]);
    let lines = vec![head_line, gaps_line(r), compliance_line(r)];
    f.render_widget(
        Paragraph::new(lines).block(Block::bordered().title(" rig ")),
        head,
    );

    let [vo_area, is_area] =
        Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(charts);
    let vo = r.vo_points();
    line_chart(f, vo_area, " v_o [V], last 10 s ", &vo, "s");
    let is = r.i_s_points(2.0);
    line_chart(f, is_area, " i_s [A], last 2 cycles ", &is, "ms");

    let [harm, dl, ev] = Layout::horizontal([
        Constraint::Length(24),
        Constraint::Length(30),
        Constraint::Min(30),
    ])
    .areas(bottom);
    let h_lines: Vec<Line> = match r.harmonics {
        Some(h) => vec![
            Line::from(format!("I1   {:8.3} A", h.fundamental_peak)),
            Line::from(format!("%I3  {:8.3}", h.pct(3))),
            Line::from(format!("%I5  {:8.3}", h.pct(5))),
            Line::from(format!("%I7  {:8.3}", h.pct(7))),
            Line::from(format!("%I9  {:8.3}", h.pct(9))),
            Line::from(format!("THD  {:8.3} %", h.thd_percent())),
            Line::from(format!("over {} cycles", h.cycles)),
        ],
        None => vec![Line::from("no line current")],
    };
    f.render_widget(
        Paragraph::new(h_lines).block(Block::bordered().title(" harmonics ")),
        harm,
    );
    let d_lines: Vec<Line> = match &r.deadline {
        Some(d) => vec![
            Line::from(format!(
                "wake p50/p99 {}/{} us",
                us(d.wake_p50_ns),
                us(d.wake_p99_ns)
            )),
            Line::from(format!("wake max     {} us", us(d.wake_max_ns))),
            Line::from(format!("exec p99     {} us", us(d.exec_p99_ns))),
            Line::from(format!("overruns     {}", d.overruns)),
            Line::from(format!("missed       {}", d.missed_periods)),
            Line::from(format!("stale        {}", d.stale_samples)),
            Line::from(format!("rec. dropped {}", d.records_dropped)),
            Line::from(format!("ticks        {}", d.ticks)),
        ],
        None => vec![Line::from("no deadline statistics yet")],
    };
    f.render_widget(
        Paragraph::new(d_lines).block(Block::bordered().title(" deadlines ")),
        dl,
    );
    let rows = usize::from(ev.height.saturating_sub(2));
    let e_lines: Vec<Line> = r
        .events
        .iter()
        .rev()
        .take(rows)
        .map(|e| {
            let latched = if e.latched.is_empty() {
                String::new()
            } else {
                format!(" [{}]", e.latched.join(","))
            };
            Line::from(vec![
                Span::raw(format!("{:>10.3} s ", e.t_ns as f64 * 1e-9)),
                Span::raw(format!("{} -> ", e.from)),
                Span::styled(e.to.label(), state_style(Some(e.to))),
                Span::raw(format!(" ({}){latched}", e.cause)),
            ])
        })
        .collect();
    f.render_widget(
        Paragraph::new(e_lines)
            .block(Block::bordered().title(format!(" events ({}, newest first) ", r.events_total))),
        ev,
    );
}

/// The daemon's declared losses: messages and, per reason, what they say
/// was lost.
fn gaps_line(r: &Rig) -> Line<'static> {
    let g = &r.gaps;
    if g.messages == 0 {
        return Line::from("gaps: none declared");
    }
    let per: Vec<String> = g
        .by_reason
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    let mut s = format!(
        "gaps: {} messages, {} lost: {}",
        g.messages,
        g.total(),
        per.join(", ")
    );
    if g.messages_lost > 0 {
        s.push_str(&format!(" ({} gap messages lost)", g.messages_lost));
    }
    Line::from(Span::styled(s, Style::new().fg(Color::Yellow)))
}

/// The compliance verdict of the newest state message's window, one
/// standard after the other with its least margin.
fn compliance_line(r: &Rig) -> Line<'static> {
    let Some(c) = r.compliance() else {
        return Line::from("compliance: no line-current harmonics yet");
    };
    let mut spans = vec![Span::raw("compliance: ")];
    for (i, v) in [&c.iec_61000_3_2_class_a, &c.ieee_519]
        .into_iter()
        .enumerate()
    {
        if i > 0 {
            spans.push(Span::raw("  "));
        }
        let verdict = if v.pass { "PASS" } else { "FAIL" };
        let colour = if v.pass { Color::Green } else { Color::Red };
        let worst = if v.worst_order == 0 {
            "TDD".to_string()
        } else {
            format!("h{}", v.worst_order)
        };
        spans.push(Span::raw(format!("{} ", v.standard)));
        spans.push(Span::styled(verdict, Style::new().fg(colour)));
        spans.push(Span::raw(format!(
            " (least margin {worst} {:+.1} %)",
            100.0 * v.worst_margin_fraction
        )));
    }
    Line::from(spans)
}

fn line_chart(f: &mut Frame, area: Rect, title: &str, data: &[(f64, f64)], x_unit: &str) {
    let block = Block::bordered().title(title.to_string());
    if data.len() < 2 {
        f.render_widget(Paragraph::new("no data").block(block), area);
        return;
    }
    let (x0, x1) = (data[0].0, data[data.len() - 1].0);
    let (lo, hi) = data
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| {
            (lo.min(y), hi.max(y))
        });
    let pad = ((hi - lo) * 0.05).max(1e-3);
    let (lo, hi) = (lo - pad, hi + pad);
    let ds = Dataset::default()
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(Style::new().fg(Color::Cyan))
        .data(data);
    let chart = Chart::new(vec![ds])
        .block(block)
        .x_axis(
            Axis::default()
                .bounds([x0, x1])
                .labels([format!("{x0:.1} {x_unit}"), format!("{:.0}", x1.abs())]),
        )
        .y_axis(
            Axis::default()
                .bounds([lo, hi])
                .labels([format!("{lo:.1}"), format!("{hi:.1}")]),
        );
    f.render_widget(chart, area);
}

#[cfg(test)]
mod tests {
    use super::super::model::synth::*;
    use super::*;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;
    use ratatui::crossterm::event::KeyEvent;

    fn text(t: &Terminal<TestBackend>) -> String {
        let b = t.backend().buffer();
        let mut s = String::new();
        for y in 0..b.area.height {
            for x in 0..b.area.width {
                s.push_str(b[(x, y)].symbol());
            }
            s.push('\n');
        }
        s
    }

    fn render(model: &Model, view: &View) -> String {
        let mut t = Terminal::new(TestBackend::new(140, 40)).unwrap();
        t.draw(|f| draw(f, model, view, 1_000_000_000)).unwrap();
        text(&t)
    }

    #[test]
    fn all_shows_the_rig_table_and_the_selected_rig() {
        let m = two_rigs();
        let mut view = View {
            all: true,
            source: "tcp/127.0.0.1:7447".into(),
            ..View::default()
        };
        let s = render(&m, &view);
        assert!(s.contains("rigs (2)"), "{s}");
        assert!(s.contains("rig-a") && s.contains("rig-b"), "{s}");
        // rig-a's detail by default: its state, v_o and harmonics.
        assert!(s.contains("state running"), "{s}");
        assert!(s.contains("v_o 400.00 V"), "{s}");
        assert!(s.contains("%I3     2.000"), "{s}");
        assert!(s.contains("wake p50/p99 4.0/12.0 us"), "{s}");
        assert!(s.contains("lost 2 (200 samples)"), "{s}");
        assert!(s.contains("ramp -> running (ramp_done)"), "{s}");
        // The table row of rig-b shows its fault.
        let row_b = s.lines().find(|l| l.contains("rig-b")).unwrap();
        assert!(
            row_b.contains("fault") && row_b.contains("overvoltage"),
            "{row_b}"
        );

        // Down selects rig-b: its detail replaces rig-a's.
        assert!(!view.key(KeyEvent::from(KeyCode::Down), &m));
        assert_eq!(view.selected.as_deref(), Some("rig-b"));
        let s = render(&m, &view);
        assert!(s.contains("state fault"), "{s}");
        assert!(s.contains("faults overvoltage"), "{s}");
        assert!(s.contains("running -> fault (trip) [overvoltage]"), "{s}");
        // Wraps around.
        view.key(KeyEvent::from(KeyCode::Down), &m);
        assert_eq!(view.selected.as_deref(), Some("rig-a"));
        assert!(view.key(KeyEvent::from(KeyCode::Char('q')), &m));
        assert!(view.key(KeyEvent::from(KeyCode::Esc), &m));
    }

    #[test]
    fn the_verdict_and_the_gaps_are_shown() {
        use vsc_payload::{GapMsg, GapReason, StateMsg};
        use vsc_telemetry::Incoming;
        let mut m = two_rigs();
        let s = render(&m, &View::default());
        assert!(s.contains("gaps: none declared"), "{s}");
        assert!(
            s.contains("compliance: no line-current harmonics yet"),
            "{s}"
        );
        let mut pct = vec![0.0; 40];
        pct[1] = 100.0;
        pct[3] = 3.0;
        m.ingest(
            Incoming::State {
                rig: "rig-a".into(),
                msg_seq: 0,
                msg: StateMsg {
                    state: DaemonState::Running,
                    i3_percent: Some(3.0),
                    i1_peak_a: Some(5.9),
                    harmonics_percent: pct,
                    ..StateMsg::default()
                },
            },
            1_000_000_000,
        );
        m.ingest(
            Incoming::Gap {
                rig: "rig-a".into(),
                msg_seq: 0,
                msg: GapMsg {
                    t_ns: 1,
                    channel: "telemetry/samples".into(),
                    first_seq: 50,
                    last_seq: 51,
                    count: 2,
                    reason: GapReason::PublisherQueueFull,
                },
            },
            1_000_000_000,
        );
        let mut t = Terminal::new(TestBackend::new(200, 40)).unwrap();
        t.draw(|f| draw(f, &m, &View::default(), 1_000_000_000))
            .unwrap();
        let s = text(&t);
        assert!(
            s.contains("IEC 61000-3-2:2018+A1:2020 class A PASS (least margin h3 +94.6 %)"),
            "{s}"
        );
        assert!(
            s.contains("IEEE 519-2022 Table 2, I_SC/I_L <20 PASS (least margin h3 +25.0 %)"),
            "{s}"
        );
        assert!(
            s.contains("gaps: 1 messages, 2 lost: publisher_queue_full 2"),
            "{s}"
        );
    }

    #[test]
    fn one_rig_and_waiting() {
        let m = two_rigs();
        let view = View {
            all: false,
            selected: Some("rig-b".into()),
            source: "tcp/127.0.0.1:7447".into(),
            closed: false,
            client_dropped: 3,
        };
        let s = render(&m, &view);
        assert!(!s.contains("rigs (2)"), "{s}");
        assert!(s.contains("rig-b") && s.contains("state fault"), "{s}");
        assert!(!s.contains("rig-a"), "{s}");
        assert!(s.contains("no deadline statistics yet"), "{s}");
        assert!(s.contains("dropped (monitor lagging): 3"), "{s}");

        let view = View {
            selected: Some("rig-z".into()),
            ..view
        };
        let s = render(&m, &view);
        assert!(s.contains("waiting for rig-z on tcp/127.0.0.1:7447"), "{s}");
    }
}
