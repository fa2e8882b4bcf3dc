//! `freeplay monitor`: a live terminal view (ratatui) of every surface a
//! node on this machine publishes over iceoryx2, a `--once --json` snapshot
//! for scripts, and `--bench`, the one-way latency benchmark.

use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use clap::Args;
use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Direction, Layout};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph, Row, Table, TableState};
use serde_json::json;

use super::print_json;
use freeplay::local::{monotonic_ns, LocalSample, LocalSubscriber};

#[derive(Debug, Args)]
#[command(after_help = "Keys: q or Ctrl-C quits, ↑/↓ (or k/j) selects the surface whose traces are drawn.\n\
Examples:\n  freeplay monitor\n  freeplay monitor --once --json     (one snapshot of every surface)\n  freeplay monitor --bench 10 --json (one-way latency from the node's real-time thread)")]
pub struct MonitorArgs {
    /// Print one snapshot of every surface and exit (with --json: one JSON object).
    #[arg(long)]
    pub once: bool,
    /// One JSON object on stdout (with --once or --bench).
    #[arg(long)]
    pub json: bool,
    /// Seconds of trace shown.
    #[arg(long, default_value_t = 5.0)]
    pub window: f64,
    /// Measure one-way latency and sample rate for this many seconds (busy-polling), then exit.
    #[arg(long, value_name = "SECONDS")]
    pub bench: Option<f64>,
    /// With --once/--bench: wait this long for surfaces to appear, seconds.
    #[arg(long, default_value_t = 3.0)]
    pub wait: f64,
    /// The ROS domain whose surfaces to show (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long, conflicts_with = "all_domains")]
    pub domain: Option<u16>,
    /// Show the surfaces of every domain, named DOMAIN/SURFACE.
    #[arg(long)]
    pub all_domains: bool,
}

impl MonitorArgs {
    /// The domain watched (None: all), as the node picks its own.
    fn domain(&self) -> anyhow::Result<Option<u16>> {
        if self.all_domains {
            return Ok(None);
        }
        if let Some(d) = self.domain {
            return Ok(Some(d));
        }
        match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => Ok(Some(v.trim().parse().map_err(|_| super::UsageError(format!("ROS_DOMAIN_ID={v:?} is not a domain number")))?)),
            _ => Ok(Some(0)),
        }
    }
}

/// What the monitor keeps of one surface.
struct View {
    name: String,
    last: Option<LocalSample>,
    pitch_deg: VecDeque<(f64, f64)>,
    plunge_mm: VecDeque<(f64, f64)>,
    received: u64,
    rate_hz: f64,
    window_count: u64,
}

impl View {
    fn new(name: String) -> Self {
        Self { name, last: None, pitch_deg: VecDeque::new(), plunge_mm: VecDeque::new(), received: 0, rate_hz: 0.0, window_count: 0 }
    }
    fn push(&mut self, s: &LocalSample, window_s: f64) {
        // Traces keep every 5th sample (200 points a second at 1 kHz).
        if s.step % 5 == 0 {
            self.pitch_deg.push_back((s.sim_time_s, s.pitch_rad.to_degrees()));
            self.plunge_mm.push_back((s.sim_time_s, s.plunge_m * 1e3));
            while self.pitch_deg.front().is_some_and(|p| p.0 < s.sim_time_s - window_s) {
                self.pitch_deg.pop_front();
                self.plunge_mm.pop_front();
            }
        }
        self.last = Some(*s);
        self.received += 1;
        self.window_count += 1;
    }
}

fn state_color(state: u8) -> Color {
    match state {
        0 => Color::Green,
        1 => Color::Yellow,
        2 => Color::Magenta,
        3 => Color::Red,
        _ => Color::Gray,
    }
}

fn snapshot_json(views: &[View]) -> serde_json::Value {
    let finite = |v: f64| if v.is_finite() { json!(v) } else { serde_json::Value::Null };
    json!({
        "surfaces": views.iter().filter_map(|v| v.last.map(|s| json!({
            "name": v.name,
            "step": s.step,
            "sim_time_s": s.sim_time_s,
            "state": s.state_name(),
            "flag": s.flag != 0,
            "period": s.period,
            "pitch_rad": s.pitch_rad,
            "plunge_m": s.plunge_m,
            "true_airspeed_m_s": s.true_airspeed_m_s,
            "reduced_velocity": s.reduced_velocity,
            "amplitude_rad": s.amplitude_rad,
            "frequency_hz": finite(s.frequency_hz),
            "flutter_margin": s.flutter_margin,
            "linear_flutter_airspeed_m_s": s.linear_flutter_airspeed_m_s,
            "damping_ratio": finite(s.damping_ratio),
            "measured_flutter_airspeed_m_s": finite(s.measured_flutter_airspeed_m_s),
            "measured_flutter_margin": finite(s.measured_flutter_margin),
        }))).collect::<Vec<_>>()
    })
}

/// Subscribes to whatever is there, waiting up to `wait_s` for the first surface.
fn connect(args: &MonitorArgs, wait_s: f64) -> anyhow::Result<LocalSubscriber> {
    let mut local = LocalSubscriber::new(args.domain()?)?;
    let deadline = Instant::now() + Duration::from_secs_f64(wait_s);
    loop {
        local.refresh()?;
        if !local.surfaces.is_empty() || Instant::now() >= deadline {
            return Ok(local);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

pub fn run(args: &MonitorArgs) -> anyhow::Result<()> {
    if let Some(seconds) = args.bench {
        return bench(args, seconds);
    }
    if args.once {
        return once(args);
    }
    tui(args)
}

fn once(args: &MonitorArgs) -> anyhow::Result<()> {
    let local = connect(args, args.wait)?;
    let mut views: Vec<View> = local.surfaces.iter().map(|s| View::new(s.name.clone())).collect();
    let deadline = Instant::now() + Duration::from_secs_f64(args.wait.max(0.5));
    while Instant::now() < deadline && views.iter().any(|v| v.last.is_none()) {
        for (s, v) in local.surfaces.iter().zip(views.iter_mut()) {
            s.drain(|sample| v.push(sample, args.window))?;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // One more drain so that the snapshot is current.
    for (s, v) in local.surfaces.iter().zip(views.iter_mut()) {
        s.drain(|sample| v.push(sample, args.window))?;
    }
    let snapshot = snapshot_json(&views);
    if args.json {
        return print_json(&snapshot);
    }
    if views.is_empty() {
        let on = args.domain()?.map_or("any ROS domain".to_string(), |d| format!("ROS domain {d}"));
        println!("no freeplay surfaces on {on} on this machine (is `freeplay run` going? --all-domains shows every domain)");
    }
    for v in &views {
        if let Some(s) = v.last {
            println!(
                "{:<14} {:<9} flag {:<4} step {:>9}  pitch {:+8.3}°  plunge {:+8.2} mm  airspeed {:6.2} m/s  V {:.3}  amplitude {:.3}°  frequency {:.2} Hz  damping {}  margin {:+.3}  measured margin {}",
                v.name, s.state_name(), if s.flag != 0 { "UP" } else { "down" }, s.step, s.pitch_rad.to_degrees(), s.plunge_m * 1e3,
                s.true_airspeed_m_s, s.reduced_velocity, s.amplitude_rad.to_degrees(), if s.frequency_hz.is_finite() { s.frequency_hz } else { 0.0 },
                or_dash(s.damping_ratio, false), s.flutter_margin, or_dash(s.measured_flutter_margin, true)
            );
        }
    }
    Ok(())
}

/// One-way latency (the real-time thread's publish to this process's
/// receive, CLOCK_MONOTONIC) and sample rate per surface, busy-polling.
fn bench(args: &MonitorArgs, seconds: f64) -> anyhow::Result<()> {
    let mut local = connect(args, args.wait)?;
    // Let every surface of the node appear.
    std::thread::sleep(Duration::from_millis(300));
    local.refresh()?;
    anyhow::ensure!(!local.surfaces.is_empty(), "no freeplay surfaces found in {} s", args.wait);
    for s in &local.surfaces {
        s.drain(|_| {})?; // discard what queued up before the measurement
    }
    let mut histogram = vec![0u64; 100_001]; // 0.1 µs bins up to 10 ms
    let (mut count, mut max_ns, mut gaps) = (0u64, 0u64, 0u64);
    let mut last_step = vec![None::<u64>; local.surfaces.len()];
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(seconds);
    while Instant::now() < end {
        for (i, s) in local.surfaces.iter().enumerate() {
            s.drain(|sample| {
                let latency = monotonic_ns().saturating_sub(sample.published_monotonic_ns);
                histogram[((latency / 100) as usize).min(100_000)] += 1;
                max_ns = max_ns.max(latency);
                count += 1;
                if let Some(prev) = last_step[i] {
                    gaps += sample.step.saturating_sub(prev + 1);
                }
                last_step[i] = Some(sample.step);
            })?;
        }
        std::hint::spin_loop();
    }
    let elapsed = start.elapsed().as_secs_f64();
    let percentile = |p: f64| {
        let target = (count as f64 * p).ceil() as u64;
        let mut seen = 0;
        for (bin, n) in histogram.iter().enumerate() {
            seen += n;
            if seen >= target.max(1) {
                return bin as f64 * 0.1;
            }
        }
        f64::NAN
    };
    let result = json!({
        "surfaces": local.surfaces.len(),
        "seconds": elapsed,
        "samples": count,
        "rate_per_surface_hz": count as f64 / elapsed / local.surfaces.len() as f64,
        "lost_samples": gaps,
        "latency_p50_us": percentile(0.5),
        "latency_p99_us": percentile(0.99),
        "latency_max_us": max_ns as f64 * 1e-3,
    });
    if args.json {
        return print_json(&result);
    }
    println!(
        "{} surfaces, {:.1} s: {} samples ({:.0} per surface per second, {} lost); one-way latency p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        result["surfaces"], elapsed, count, result["rate_per_surface_hz"].as_f64().unwrap_or(0.0), gaps,
        result["latency_p50_us"].as_f64().unwrap_or(0.0), result["latency_p99_us"].as_f64().unwrap_or(0.0), result["latency_max_us"].as_f64().unwrap_or(0.0)
    );
    Ok(())
}

fn tui(args: &MonitorArgs) -> anyhow::Result<()> {
    let stop = super::node::stop_flag_with(false);
    let mut local = LocalSubscriber::new(args.domain()?)?;
    let mut views: Vec<View> = Vec::new();
    let mut notices: VecDeque<String> = VecDeque::new();
    let started = Instant::now();
    let notice = |text: String, notices: &mut VecDeque<String>| {
        notices.push_back(format!("{:7.1} s  {text}", started.elapsed().as_secs_f64()));
        while notices.len() > 4 {
            notices.pop_front();
        }
    };
    notice(args.domain()?.map_or("watching for freeplay/<domain>/*/sample services of every domain".to_string(), |d| format!("watching for freeplay/{d}/*/sample services (ROS domain {d})")), &mut notices);
    let mut selected = TableState::default().with_selected(Some(0));
    let mut next_refresh = Instant::now();
    let mut next_rate = Instant::now() + Duration::from_secs(1);
    // ratatui::init restores the terminal on panic too.
    let mut terminal = ratatui::init();
    let outcome = (|| -> anyhow::Result<()> {
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            if Instant::now() >= next_refresh {
                next_refresh += Duration::from_millis(500);
                let (new, gone) = local.refresh()?;
                for name in gone {
                    views.retain(|v| v.name != name);
                    notice(format!("{name} disappeared"), &mut notices);
                }
                for name in new {
                    notice(format!("{name} appeared"), &mut notices);
                    views.push(View::new(name));
                }
                views.sort_by(|a, b| a.name.cmp(&b.name));
            }
            for s in &local.surfaces {
                if let Some(v) = views.iter_mut().find(|v| v.name == s.name) {
                    s.drain(|sample| v.push(sample, args.window))?;
                }
            }
            if Instant::now() >= next_rate {
                next_rate += Duration::from_secs(1);
                for v in &mut views {
                    v.rate_hz = v.window_count as f64;
                    v.window_count = 0;
                }
            }
            let n = views.len();
            if let Some(i) = selected.selected() {
                if n > 0 && i >= n {
                    selected.select(Some(n - 1));
                }
            }
            terminal.draw(|frame| draw(frame, &views, &notices, &mut selected, args.window))?;
            if event::poll(Duration::from_millis(33))? {
                if let Event::Key(key) = event::read()? {
                    if key.kind != KeyEventKind::Press {
                        continue;
                    }
                    match key.code {
                        KeyCode::Char('q') | KeyCode::Esc => return Ok(()),
                        KeyCode::Char('c') if key.modifiers.contains(KeyModifiers::CONTROL) => return Ok(()),
                        KeyCode::Down | KeyCode::Char('j') => selected.select(Some((selected.selected().unwrap_or(0) + 1).min(n.saturating_sub(1)))),
                        KeyCode::Up | KeyCode::Char('k') => selected.select(Some(selected.selected().unwrap_or(0).saturating_sub(1))),
                        _ => {}
                    }
                }
            }
        }
    })();
    ratatui::restore();
    outcome
}

fn draw(frame: &mut ratatui::Frame, views: &[View], notices: &VecDeque<String>, selected: &mut TableState, window_s: f64) {
    let area = frame.area();
    let table_height = (views.len() as u16 + 3).clamp(4, area.height / 2);
    let rows = Layout::default()
        .direction(Direction::Vertical)
        .constraints([Constraint::Length(1), Constraint::Length(table_height), Constraint::Min(6), Constraint::Length(notices.len() as u16 + 2)])
        .split(area);
    let title = Line::from(vec![
        Span::styled(" freeplay monitor ", Style::default().add_modifier(Modifier::BOLD | Modifier::REVERSED)),
        Span::raw(format!("  {} surface(s) over iceoryx2 · q quits · ↑/↓ selects", views.len())),
    ]);
    frame.render_widget(Paragraph::new(title), rows[0]);

    let header = Row::new(["surface", "state", "flag", "amplitude °", "freq Hz", "damping ζ", "airspeed m/s", "V", "margin", "measured", "step", "rate/s"]).style(Style::default().add_modifier(Modifier::BOLD));
    let body: Vec<Row> = views
        .iter()
        .map(|v| match v.last {
            Some(s) => Row::new(vec![
                Span::raw(v.name.clone()),
                Span::styled(
                    if s.period > 0 && s.state == 1 { format!("LCO p{}", s.period) } else { s.state_name().to_string() },
                    Style::default().fg(state_color(s.state)).add_modifier(Modifier::BOLD),
                ),
                Span::styled(if s.flag != 0 { "UP" } else { "down" }, Style::default().fg(if s.flag != 0 { Color::Red } else { Color::Green })),
                Span::raw(format!("{:.3}", s.amplitude_rad.to_degrees())),
                Span::raw(if s.frequency_hz.is_finite() { format!("{:.2}", s.frequency_hz) } else { "–".into() }),
                Span::raw(or_dash(s.damping_ratio, false)),
                Span::raw(format!("{:.2}", s.true_airspeed_m_s)),
                Span::raw(format!("{:.3}", s.reduced_velocity)),
                Span::styled(format!("{:+.3}", s.flutter_margin), Style::default().fg(if s.flutter_margin < 0.0 { Color::Red } else { Color::Reset })),
                Span::styled(or_dash(s.measured_flutter_margin, true), Style::default().fg(if s.measured_flutter_margin < 0.1 { Color::Red } else { Color::Reset })),
                Span::raw(s.step.to_string()),
                Span::raw(format!("{:.0}", v.rate_hz)),
            ]),
            None => Row::new(vec![Span::raw(v.name.clone()), Span::raw("waiting…")]),
        })
        .collect();
    let widths = [
        Constraint::Length(14),
        Constraint::Length(10),
        Constraint::Length(5),
        Constraint::Length(12),
        Constraint::Length(8),
        Constraint::Length(10),
        Constraint::Length(13),
        Constraint::Length(7),
        Constraint::Length(8),
        Constraint::Length(9),
        Constraint::Length(10),
        Constraint::Length(7),
    ];
    let table = Table::new(body, widths)
        .header(header)
        .block(Block::default().borders(Borders::ALL).title(" surfaces "))
        .row_highlight_style(Style::default().add_modifier(Modifier::REVERSED));
    frame.render_stateful_widget(table, rows[1], selected);

    let charts = Layout::default().direction(Direction::Horizontal).constraints([Constraint::Percentage(50), Constraint::Percentage(50)]).split(rows[2]);
    let chosen = selected.selected().and_then(|i| views.get(i));
    for (k, area) in charts.iter().enumerate() {
        let (label, unit) = if k == 0 { ("pitch", "°") } else { ("plunge", "mm") };
        let Some(v) = chosen else {
            frame.render_widget(Paragraph::new("no surface yet: start `freeplay run`").block(Block::default().borders(Borders::ALL).title(format!(" {label} "))), *area);
            continue;
        };
        let points: Vec<(f64, f64)> = if k == 0 { v.pitch_deg.iter().copied().collect() } else { v.plunge_mm.iter().copied().collect() };
        let t1 = points.last().map_or(window_s, |p| p.0);
        let t0 = t1 - window_s;
        let peak = points.iter().map(|p| p.1.abs()).fold(1e-6, f64::max) * 1.1;
        let color = v.last.map_or(Color::Gray, |s| state_color(s.state));
        let dataset = Dataset::default().marker(Marker::Braille).graph_type(GraphType::Line).style(Style::default().fg(color)).data(&points);
        let chart = Chart::new(vec![dataset])
            .block(Block::default().borders(Borders::ALL).title(format!(" {} {label} ({unit}), last {window_s:.0} s ", v.name)))
            .x_axis(Axis::default().bounds([t0, t1]).labels([format!("{t0:.1} s"), format!("{t1:.1} s")]))
            .y_axis(Axis::default().bounds([-peak, peak]).labels([format!("{:+.3}", -peak), "0".to_string(), format!("{peak:+.3}")]));
        frame.render_widget(chart, *area);
    }
    let lines: Vec<Line> = notices.iter().map(|n| Line::raw(n.clone())).collect();
    frame.render_widget(Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" notices ")), rows[3]);
}

/// A value for display, or "–" while it is unknown (NaN).
fn or_dash(value: f64, signed: bool) -> String {
    match (value.is_finite(), signed) {
        (false, _) => "–".into(),
        (true, true) => format!("{value:+.3}"),
        (true, false) => format!("{value:.3}"),
    }
}
