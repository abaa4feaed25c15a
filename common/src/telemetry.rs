//! Latency profiling: `tracing` spans to a Chrome/Perfetto trace file, log filtering through
//! `RUST_LOG` (lines `program: message`), and per-stage latency summaries.
//!
//! Each process writes its own trace (a JSON array of Chrome "complete" events with absolute
//! wall-clock timestamps in microseconds, so traces of different processes line up); the
//! launcher merges them into one file with one track per process and flow arrows that follow
//! each query from learner to evaluator and back ([`merge_traces`]). A process killed before it
//! closes its file leaves a valid prefix: the reader tolerates the missing `]`.

use hdrhistogram::Histogram;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};
use tracing::span::{Attributes, Id, Record};
use tracing::{Subscriber, field::Field};
use tracing_subscriber::filter::LevelFilter;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields, format};
use tracing_subscriber::layer::{Context, SubscriberExt};
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};

fn now_micros() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64() * 1e6)
        .unwrap_or(0.0)
}

thread_local! {
    static THREAD_NUMBER: u64 = {
        use std::sync::atomic::{AtomicU64, Ordering};
        static NEXT: AtomicU64 = AtomicU64::new(1);
        NEXT.fetch_add(1, Ordering::Relaxed)
    };
}

/// Where the Chrome events of this process go.
struct TraceWriter {
    out: BufWriter<File>,
    first: bool,
}

impl TraceWriter {
    fn write(&mut self, event: &Value) {
        let separator = if self.first { "" } else { ",\n" };
        self.first = false;
        let _ = write!(self.out, "{separator}{event}");
    }
}

/// A span's start time and fields, kept in the span's extensions until it closes.
struct Timing {
    start: f64,
    fields: serde_json::Map<String, Value>,
}

struct FieldVisitor<'a>(&'a mut serde_json::Map<String, Value>);

impl tracing::field::Visit for FieldVisitor<'_> {
    fn record_u64(&mut self, field: &Field, value: u64) {
        self.0.insert(field.name().into(), json!(value));
    }
    fn record_i64(&mut self, field: &Field, value: i64) {
        self.0.insert(field.name().into(), json!(value));
    }
    fn record_f64(&mut self, field: &Field, value: f64) {
        self.0.insert(field.name().into(), json!(value));
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        self.0.insert(field.name().into(), json!(value));
    }
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        self.0
            .insert(field.name().into(), json!(format!("{value:?}")));
    }
}

/// A `tracing` layer that writes each closed span as a Chrome "X" event.
struct ChromeLayer {
    writer: Arc<Mutex<TraceWriter>>,
    pid: u32,
}

impl<S: Subscriber + for<'a> LookupSpan<'a>> Layer<S> for ChromeLayer {
    fn on_new_span(&self, attributes: &Attributes<'_>, id: &Id, context: Context<'_, S>) {
        let mut fields = serde_json::Map::new();
        attributes.record(&mut FieldVisitor(&mut fields));
        if let Some(span) = context.span(id) {
            span.extensions_mut().insert(Timing {
                start: now_micros(),
                fields,
            });
        }
    }

    fn on_record(&self, id: &Id, values: &Record<'_>, context: Context<'_, S>) {
        if let Some(span) = context.span(id)
            && let Some(timing) = span.extensions_mut().get_mut::<Timing>()
        {
            values.record(&mut FieldVisitor(&mut timing.fields));
        }
    }

    fn on_close(&self, id: Id, context: Context<'_, S>) {
        // The span ends now: what this layer does to write it down is not part of it.
        let end = now_micros();
        let Some(span) = context.span(&id) else {
            return;
        };
        let extensions = span.extensions();
        let Some(timing) = extensions.get::<Timing>() else {
            return;
        };
        let event = json!({
            "name": span.name(),
            "cat": span.metadata().target(),
            "ph": "X",
            "ts": timing.start,
            "dur": end - timing.start,
            "pid": self.pid,
            "tid": THREAD_NUMBER.with(|n| *n),
            "args": timing.fields,
        });
        if let Ok(mut writer) = self.writer.lock() {
            writer.write(&event);
        }
    }
}

/// Keeps the trace file open; closes the JSON array and flushes on drop.
pub struct TelemetryGuard {
    writer: Option<Arc<Mutex<TraceWriter>>>,
}

impl Drop for TelemetryGuard {
    fn drop(&mut self) {
        if let Some(writer) = &self.writer
            && let Ok(mut writer) = writer.lock()
        {
            let _ = writeln!(writer.out, "\n]");
            let _ = writer.out.flush();
        }
    }
}

/// The log filter without `RUST_LOG`: irle's own messages, and only warnings of the libraries
/// below it (zenoh, iceoryx2), but for zenoh's warning at every start that gossip is off (the
/// bridge turns it off on purpose: it has no region gateways to de-duplicate) and its warnings
/// of a query's timeout, which the bridge says in plain words (or a person is taking their time).
pub const DEFAULT_LOG_FILTER: &str = "warn,irle=info,zenoh::net::routing::hat::peer=error,\
    zenoh::net::routing::dispatcher::queries=error";

/// Installs logging to stderr (filtered by `RUST_LOG`, default [`DEFAULT_LOG_FILTER`]), each line starting
/// with `program`, and, with `trace`, the Chrome trace of this process's spans (every span at
/// `info` or above).
pub fn init(program: &str, trace: Option<&Path>) -> std::io::Result<TelemetryGuard> {
    let logs =
        tracing_subscriber::fmt::layer()
            .with_writer(std::io::stderr)
            .event_format(PlainLines {
                program: program.to_string(),
            })
            .with_filter(EnvFilter::builder().parse_lossy(
                std::env::var("RUST_LOG").unwrap_or_else(|_| DEFAULT_LOG_FILTER.into()),
            ))
            .with_filter(EventsOnly);
    // A second init (tests, embedded use) keeps the first subscriber; that is fine. Without a
    // trace there is no trace layer at all (an absent `Option` layer would take every span).
    let Some(path) = trace else {
        let _ = tracing_subscriber::registry().with(logs).try_init();
        return Ok(TelemetryGuard { writer: None });
    };
    let mut out = BufWriter::new(File::create(path)?);
    writeln!(out, "[")?;
    let writer = Arc::new(Mutex::new(TraceWriter { out, first: true }));
    let chrome = ChromeLayer {
        writer: writer.clone(),
        pid: std::process::id(),
    }
    .with_filter(LevelFilter::INFO);
    let _ = tracing_subscriber::registry()
        .with(logs)
        .with(chrome)
        .try_init();
    Ok(TelemetryGuard {
        writer: Some(writer),
    })
}

/// The log layer's second filter: events only. Log lines show no span context, and formatting
/// each span's fields was 18% of a busy evaluator's time (BENCHMARKS §1); a span callsite is
/// never of interest, so without a trace file spans cost nothing.
struct EventsOnly;

impl<S> tracing_subscriber::layer::Filter<S> for EventsOnly {
    fn enabled(&self, metadata: &tracing::Metadata<'_>, _: &Context<'_, S>) -> bool {
        metadata.is_event()
    }

    fn callsite_enabled(
        &self,
        metadata: &'static tracing::Metadata<'static>,
    ) -> tracing::subscriber::Interest {
        if metadata.is_event() {
            tracing::subscriber::Interest::sometimes()
        } else {
            tracing::subscriber::Interest::never()
        }
    }
}

/// Log lines as a command-line tool writes them: `program: message`, with `warning:` or
/// `error:` before the message at those levels.
struct PlainLines {
    program: String,
}

impl<S, N> FormatEvent<S, N> for PlainLines
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        context: &FmtContext<'_, S, N>,
        mut writer: format::Writer<'_>,
        event: &tracing::Event<'_>,
    ) -> std::fmt::Result {
        write!(writer, "{}: ", self.program)?;
        match *event.metadata().level() {
            tracing::Level::INFO => {}
            tracing::Level::WARN => write!(writer, "warning: ")?,
            tracing::Level::ERROR => write!(writer, "error: ")?,
            level => write!(writer, "{}: ", level.as_str().to_lowercase())?,
        }
        context
            .field_format()
            .format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

/// Reads a trace written by [`init`], tolerating a missing closing bracket.
pub fn read_trace(path: &Path) -> std::io::Result<Vec<Value>> {
    let text = std::fs::read_to_string(path)?;
    let trimmed = text.trim_end();
    let body = trimmed
        .strip_suffix(']')
        .unwrap_or(trimmed)
        .trim_end()
        .trim_end_matches(',');
    let fixed = format!("{body}\n]");
    serde_json::from_str::<Vec<Value>>(&fixed).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{}: {e}", path.display()),
        )
    })
}

/// One process's trace for [`merge_traces`]: the file and the track name to show.
#[derive(Debug, Clone)]
pub struct TracePart {
    /// The trace file the process wrote.
    pub path: PathBuf,
    /// The track's name, e.g. "learner crawler-w1".
    pub label: String,
}

/// Merges per-process traces into one Chrome trace: a named track per process, and a flow
/// arrow from each learner's `verdict_request` span to the evaluator's `evaluator_decide` span
/// of the same (learner, query_id). Returns every "X" event, for [`latency_summary`].
pub fn merge_traces(parts: &[TracePart], output: Option<&Path>) -> std::io::Result<Vec<Value>> {
    let mut events = Vec::new();
    let mut metadata = Vec::new();
    for part in parts {
        let Ok(part_events) = read_trace(&part.path) else {
            continue;
        };
        if let Some(pid) = part_events.first().and_then(|e| e["pid"].as_u64()) {
            metadata.push(json!({"ph": "M", "name": "process_name", "pid": pid, "tid": 0, "args": {"name": part.label}}));
        }
        events.extend(part_events);
    }
    if let Some(output) = output {
        let key = |e: &Value| {
            (
                e["args"]["learner"].as_str().map(String::from),
                e["args"]["query_id"].as_u64(),
            )
        };
        let mut decides: BTreeMap<(String, u64), &Value> = BTreeMap::new();
        for event in events.iter().filter(|e| e["name"] == "evaluator_decide") {
            if let (Some(learner), Some(query)) = key(event) {
                decides.insert((learner, query), event);
            }
        }
        let mut flows = Vec::new();
        // A request span covers a batch of `count` consecutive query ids.
        for event in events.iter().filter(|e| e["name"] == "verdict_request") {
            let (Some(learner), Some(first)) = key(event) else {
                continue;
            };
            let count = event["args"]["count"].as_u64().unwrap_or(1);
            for query in first..first + count {
                if let Some(decide) = decides.get(&(learner.clone(), query)) {
                    let flow_id = flows.len() / 2;
                    flows.push(json!({"ph": "s", "name": "query", "cat": "query", "id": flow_id, "ts": event["ts"], "pid": event["pid"], "tid": event["tid"]}));
                    flows.push(json!({"ph": "f", "bp": "e", "name": "query", "cat": "query", "id": flow_id, "ts": decide["ts"], "pid": decide["pid"], "tid": decide["tid"]}));
                }
            }
        }
        let mut out = BufWriter::new(File::create(output)?);
        writeln!(out, "[")?;
        let all: Vec<&Value> = metadata.iter().chain(&events).chain(&flows).collect();
        for (i, event) in all.iter().enumerate() {
            let separator = if i + 1 < all.len() { "," } else { "" };
            writeln!(out, "{event}{separator}")?;
        }
        writeln!(out, "]")?;
        out.flush()?;
    }
    Ok(events)
}

/// Latency of one stage: count and percentiles in microseconds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StageLatency {
    /// The span name.
    pub stage: String,
    /// How many spans.
    pub count: u64,
    /// Median, microseconds.
    pub p50_us: f64,
    /// 90th percentile, microseconds.
    pub p90_us: f64,
    /// 99th percentile, microseconds.
    pub p99_us: f64,
    /// Maximum, microseconds.
    pub max_us: f64,
}

/// Per-stage latency from "X" events, from HDR histograms (3 significant digits), by stage name.
pub fn latency_summary(events: &[Value]) -> Vec<StageLatency> {
    let mut histograms: BTreeMap<String, Histogram<u64>> = BTreeMap::new();
    for event in events.iter().filter(|e| e["ph"] == "X") {
        let (Some(name), Some(duration)) = (event["name"].as_str(), event["dur"].as_f64()) else {
            continue;
        };
        let Ok(fresh) = Histogram::<u64>::new(3) else {
            continue;
        };
        let histogram = histograms.entry(name.to_string()).or_insert(fresh);
        // Nanosecond resolution; at least 1 so sub-nanosecond spans still count.
        let _ = histogram.record((duration * 1000.0).max(1.0) as u64);
    }
    histograms
        .into_iter()
        .map(|(stage, h)| StageLatency {
            stage,
            count: h.len(),
            p50_us: h.value_at_quantile(0.5) as f64 / 1000.0,
            p90_us: h.value_at_quantile(0.9) as f64 / 1000.0,
            p99_us: h.value_at_quantile(0.99) as f64 / 1000.0,
            max_us: h.max() as f64 / 1000.0,
        })
        .collect()
}

/// The summary as an aligned text table.
pub fn render_summary(stages: &[StageLatency]) -> String {
    let mut out = format!(
        "{:<20} {:>8} {:>10} {:>10} {:>10} {:>10}\n",
        "stage", "count", "p50 us", "p90 us", "p99 us", "max us"
    );
    for s in stages {
        out.push_str(&format!(
            "{:<20} {:>8} {:>10.1} {:>10.1} {:>10.1} {:>10.1}\n",
            s.stage, s.count, s.p50_us, s.p90_us, s.p99_us, s.max_us
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_percentiles_and_tolerant_reading() {
        let events: Vec<Value> = (1..=100)
            .map(|i| json!({"ph": "X", "name": "stage", "dur": i as f64}))
            .collect();
        let summary = latency_summary(&events);
        assert_eq!(summary.len(), 1);
        assert_eq!(summary[0].count, 100);
        assert!((summary[0].p50_us - 50.0).abs() < 0.1, "{summary:?}");
        assert!((summary[0].max_us - 100.0).abs() < 0.1);
        let dir = std::env::temp_dir().join(format!("irle-telemetry-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cut.json");
        std::fs::write(&path, "[\n{\"ph\":\"X\",\"name\":\"a\",\"dur\":1.0},\n{\"ph\":\"X\",\"name\":\"b\",\"dur\":2.0}").unwrap();
        assert_eq!(read_trace(&path).unwrap().len(), 2);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
