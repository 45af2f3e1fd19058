//! One log format for every skelstream process, on `tracing`.
//!
//! [`init`] installs a `tracing-subscriber` that writes one line per event
//! to stderr: the time (UTC, RFC 3339), the level, the process's name and
//! pid, the message and its fields. `RUST_LOG` filters with `EnvFilter`'s
//! syntax (default `info`); `SKELSTREAM_LOG_FORMAT=json` (what
//! `skelstream --log-format json` sets for itself and the processes it
//! starts) writes one JSON object per line instead, for log shippers.
//! iceoryx2 logs through its `tracing` logger and zenoh through `tracing`
//! itself, so their events reach the same subscriber and filter.

use std::fmt::Write as _;

use tracing::field::{Field, Visit};
use tracing::{Event, Subscriber};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::time::{FormatTime, SystemTime};
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;

/// The variable that chooses the format (`text` or `json`), inherited by
/// the processes a launcher starts.
pub const FORMAT_VAR: &str = "SKELSTREAM_LOG_FORMAT";

/// The filter when `RUST_LOG` is unset.
pub const DEFAULT_FILTER: &str = "info";

/// How log lines are written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LogFormat {
    /// `2026-12-17T14:50:01.123456Z  WARN skelstream-distmap[4242]: message key=value`
    /// (a dependency's event names its target after the pid)
    #[default]
    Text,
    /// One JSON object per line: `timestamp`, `level`, `process`, `pid`,
    /// `target`, `message` and the event's other fields.
    Json,
}

impl LogFormat {
    /// The name `SKELSTREAM_LOG_FORMAT` takes.
    pub fn name(self) -> &'static str {
        match self {
            LogFormat::Text => "text",
            LogFormat::Json => "json",
        }
    }

    /// The format `SKELSTREAM_LOG_FORMAT` names (text when unset), or what
    /// it holds when that is neither.
    pub fn from_env() -> Result<LogFormat, String> {
        match std::env::var(FORMAT_VAR) {
            Err(_) => Ok(LogFormat::Text),
            Ok(v) if v == "text" || v.is_empty() => Ok(LogFormat::Text),
            Ok(v) if v == "json" => Ok(LogFormat::Json),
            Ok(v) => Err(v),
        }
    }
}

/// Installs the process's subscriber (once; later calls do nothing), in
/// the format `SKELSTREAM_LOG_FORMAT` names. A `RUST_LOG` or a format
/// that cannot be read is said in a warning and the defaults are used.
pub fn init(process: &str) {
    let (format, bad_format) = match LogFormat::from_env() {
        Ok(f) => (f, None),
        Err(v) => (LogFormat::Text, Some(v)),
    };
    let (filter, bad_filter) = match std::env::var("RUST_LOG") {
        Ok(v) if !v.trim().is_empty() => match tracing_subscriber::EnvFilter::try_new(&v) {
            Ok(f) => (f, None),
            Err(e) => (
                tracing_subscriber::EnvFilter::new(DEFAULT_FILTER),
                Some(format!("RUST_LOG={v:?} is not a filter ({e})")),
            ),
        },
        _ => (tracing_subscriber::EnvFilter::new(DEFAULT_FILTER), None),
    };
    // iceoryx2 filters before it formats: let through what the filter
    // may want (its own IOX2_LOG_LEVEL, when set, still decides).
    use iceoryx2::prelude::LogLevel;
    let most = match filter.max_level_hint() {
        Some(l) if l >= tracing::level_filters::LevelFilter::TRACE => LogLevel::Trace,
        Some(l) if l >= tracing::level_filters::LevelFilter::DEBUG => LogLevel::Debug,
        Some(l) if l >= tracing::level_filters::LevelFilter::INFO => LogLevel::Info,
        Some(l) if l >= tracing::level_filters::LevelFilter::WARN => LogLevel::Warn,
        _ => LogLevel::Error,
    };
    iceoryx2::prelude::set_log_level_from_env_or(most);
    let installed = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false)
        .event_format(Line {
            process: process.to_string(),
            pid: std::process::id(),
            json: format == LogFormat::Json,
        })
        .try_init()
        .is_ok();
    if installed {
        if let Some(v) = bad_format {
            tracing::warn!("{FORMAT_VAR}={v:?} is neither `text` nor `json`: writing text");
        }
        if let Some(why) = bad_filter {
            tracing::warn!("{why}: using `{DEFAULT_FILTER}`");
        }
    }
}

/// A multi-line error text (clap's, say) as one line: its lines trimmed
/// and joined, the usage and hint lines left out.
pub fn one_line(text: &str) -> String {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with("Usage:") && !l.starts_with("For more"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The one line of an event.
struct Line {
    process: String,
    pid: u32,
    json: bool,
}

impl<S, N> FormatEvent<S, N> for Line
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut w: Writer<'_>,
        event: &Event<'_>,
    ) -> std::fmt::Result {
        let mut time = String::new();
        SystemTime.format_time(&mut Writer::new(&mut time))?;
        let meta = event.metadata();
        if !self.json {
            write!(
                w,
                "{time} {:>5} {}[{}]",
                meta.level(),
                self.process,
                self.pid
            )?;
            // Where an event of a dependency (iceoryx2, zenoh) comes from.
            if !meta.target().starts_with("skelstream") {
                write!(w, " {}", meta.target())?;
            }
            w.write_str(": ")?;
            ctx.field_format().format_fields(w.by_ref(), event)?;
            return writeln!(w);
        }
        let mut fields = Json(serde_json::Map::new());
        fields.0.insert("timestamp".into(), time.into());
        fields
            .0
            .insert("level".into(), meta.level().as_str().into());
        fields
            .0
            .insert("process".into(), self.process.as_str().into());
        fields.0.insert("pid".into(), self.pid.into());
        fields.0.insert("target".into(), meta.target().into());
        event.record(&mut fields);
        writeln!(w, "{}", serde_json::Value::Object(fields.0))
    }
}

/// An event's fields as JSON values (numbers and booleans kept as such).
struct Json(serde_json::Map<String, serde_json::Value>);

impl Visit for Json {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        let mut s = String::new();
        let _ = write!(s, "{value:?}");
        self.0.insert(field.name().into(), s.into());
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        self.0.insert(field.name().into(), value.into());
    }
    fn record_i64(&mut self, field: &Field, value: i64) {
        self.0.insert(field.name().into(), value.into());
    }
    fn record_u64(&mut self, field: &Field, value: u64) {
        self.0.insert(field.name().into(), value.into());
    }
    fn record_f64(&mut self, field: &Field, value: f64) {
        self.0.insert(field.name().into(), value.into());
    }
    fn record_bool(&mut self, field: &Field, value: bool) {
        self.0.insert(field.name().into(), value.into());
    }
}
