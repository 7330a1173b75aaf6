//! How a logger's text exports map onto the site: the optional `[import]` section and the
//! channels' `column` and `scale` keys, read by `bridgewatch import` (`docs/site-file.md`,
//! "Importing logger exports").
//!
//! It exists because a real logger does not write bridgewatch recordings: it exports events or
//! continuous logs as text, one column per channel in its own units. The site file says which
//! column is which channel, what the logger's unit is worth in the channel's `units` (or that
//! nobody knows yet: the calibration absorbs it), where the time is and how it is written. This
//! module only validates those keys into an [`ImportConfig`]; reading the files is the service's
//! `ingest::import`.

use super::file::SiteFile;
use super::{Channel, ConfigError};

// The raw shapes of `[import]` and of a channel's `column`/`scale` are part of the site file's
// schema (`file.rs`); this module turns them into the validated `ImportConfig`.
pub use super::file::{ColumnRef, HeaderSpec, ImportSection, ScaleSpec};

/// How the time column is written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TimeFormat {
    /// Seconds since the file's start time (from its `# start:` header line or its name).
    Seconds,
    /// Seconds since the Unix epoch (UTC).
    UnixSeconds,
    /// Milliseconds since the Unix epoch (UTC).
    UnixMillis,
    /// RFC 3339 (`2026-12-18T10:00:00.125Z`, an offset instead of `Z` allowed).
    Rfc3339,
    /// A pattern of `%Y %m %d %H %M %S %f` (fraction of a second) and literal text, UTC.
    Pattern(String),
}

impl TimeFormat {
    /// True when the time needs a start time from the file (relative seconds).
    pub fn is_relative(&self) -> bool {
        *self == TimeFormat::Seconds
    }
}

/// The cell separator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Separator {
    /// Tab if the first data line has one, else comma, else semicolon, else whitespace.
    Auto,
    Tab,
    Comma,
    Semicolon,
    /// Any run of spaces and tabs.
    Whitespace,
}

/// Whether the first non-comment line is a header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeaderMode {
    /// A header when none of its cells is a number.
    Auto,
    Yes,
    No,
}

/// One site channel's column and scale.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelColumn {
    /// Site channel id.
    pub channel: u16,
    pub column: ColumnRef,
    /// Logger unit → the channel's `units`; `None`: unknown (taken as 1, the calibration
    /// absorbs the factor).
    pub scale: Option<f64>,
    /// Logger unit → SI: `scale` (or 1) × the channel's `units` factor.
    pub to_si: f64,
}

/// The validated import settings, channels in the site's order.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportConfig {
    pub time_column: ColumnRef,
    pub time_format: TimeFormat,
    /// Pattern (as [`TimeFormat::Pattern`]) matched against a file's name without extension,
    /// giving its start time.
    pub file_time_format: Option<String>,
    pub separator: Separator,
    pub header: HeaderMode,
    pub temperature_column: Option<ColumnRef>,
    pub channels: Vec<ChannelColumn>,
}

/// Check a time pattern: only the known fields, each of the date and time present once.
pub fn check_pattern(p: &str) -> Result<(), String> {
    let mut seen = Vec::new();
    let mut it = p.chars();
    while let Some(c) = it.next() {
        if c == '%' {
            match it.next() {
                Some(f @ ('Y' | 'm' | 'd' | 'H' | 'M' | 'S' | 'f')) => {
                    if seen.contains(&f) {
                        return Err(format!("%{f} appears twice in '{p}'"));
                    }
                    seen.push(f);
                }
                Some(f) => {
                    return Err(format!(
                        "unknown field %{f} in '{p}' (use %Y %m %d %H %M %S %f)"
                    ));
                }
                None => return Err(format!("'{p}' ends with a lone %")),
            }
        }
    }
    for f in ['Y', 'm', 'd', 'H', 'M', 'S'] {
        if !seen.contains(&f) {
            return Err(format!("'{p}' lacks %{f} (a time needs %Y %m %d %H %M %S)"));
        }
    }
    Ok(())
}

/// A `time_format` value: a name or a pattern.
pub fn parse_time_format(s: &str) -> Result<TimeFormat, String> {
    Ok(match s {
        "seconds" => TimeFormat::Seconds,
        "unix_s" => TimeFormat::UnixSeconds,
        "unix_ms" => TimeFormat::UnixMillis,
        "rfc3339" => TimeFormat::Rfc3339,
        p if p.contains('%') => {
            check_pattern(p)?;
            TimeFormat::Pattern(p.to_string())
        }
        other => {
            return Err(format!(
                "unknown time format '{other}' (use seconds, unix_s, unix_ms, rfc3339 or a \
                 pattern such as \"%Y-%m-%d %H:%M:%S.%f\")"
            ));
        }
    })
}

impl ImportConfig {
    /// Validate the import keys of `file` against the site's validated `channels`; every
    /// problem as `field: message`.
    pub fn build(file: &SiteFile, channels: &[Channel]) -> Result<ImportConfig, Vec<String>> {
        let mut p = Vec::new();
        let sec = file.import.clone().unwrap_or_default();
        let time_column = sec.time_column.clone().unwrap_or(ColumnRef::Index(1));
        let time_format = match parse_time_format(sec.time_format.as_deref().unwrap_or("seconds")) {
            Ok(f) => f,
            Err(e) => {
                p.push(format!("import.time_format: {e}"));
                TimeFormat::Seconds
            }
        };
        if let Some(f) = &sec.file_time_format
            && let Err(e) = check_pattern(f)
        {
            p.push(format!("import.file_time_format: {e}"));
        }
        let separator = match sec.separator.as_deref().unwrap_or("auto") {
            "auto" => Separator::Auto,
            "tab" => Separator::Tab,
            "comma" => Separator::Comma,
            "semicolon" => Separator::Semicolon,
            "whitespace" => Separator::Whitespace,
            other => {
                p.push(format!(
                    "import.separator: unknown separator '{other}' (use auto, tab, comma, \
                     semicolon or whitespace)"
                ));
                Separator::Auto
            }
        };
        let header = match &sec.header {
            None => HeaderMode::Auto,
            Some(HeaderSpec::Flag(true)) => HeaderMode::Yes,
            Some(HeaderSpec::Flag(false)) => HeaderMode::No,
            Some(HeaderSpec::Word(w)) if w == "auto" => HeaderMode::Auto,
            Some(HeaderSpec::Word(w)) => {
                p.push(format!(
                    "import.header: '{w}' is not true, false or \"auto\""
                ));
                HeaderMode::Auto
            }
        };
        let mut refs = vec![("import.time_column".to_string(), time_column.clone())];
        if let Some(t) = &sec.temperature_column {
            refs.push(("import.temperature_column".to_string(), t.clone()));
        }
        let named = file.channels.iter().filter(|c| c.column.is_some()).count();
        if named != 0 && named != file.channels.len() {
            p.push(format!(
                "channel: {named} of {} channels name a `column`; name it for every channel or \
                 for none (then the channels are the columns after the time column, in site \
                 order)",
                file.channels.len()
            ));
        }
        let mut out = Vec::new();
        let mut next = 1usize;
        for (k, (raw, ch)) in file.channels.iter().zip(channels).enumerate() {
            let path = format!("channel[{k}] (id {})", raw.id);
            let column = match &raw.column {
                Some(c) => c.clone(),
                None => {
                    // Positional default: skip the time and temperature columns.
                    while refs.iter().any(|(_, r)| *r == ColumnRef::Index(next)) {
                        next += 1;
                    }
                    let c = ColumnRef::Index(next);
                    next += 1;
                    c
                }
            };
            if column == ColumnRef::Index(0) {
                p.push(format!("{path}.column: columns are numbered from 1"));
            }
            refs.push((format!("{path}.column"), column.clone()));
            let scale = match &raw.scale {
                None => Some(1.0),
                Some(ScaleSpec::Factor(f)) if f.is_finite() && *f != 0.0 => Some(*f),
                Some(ScaleSpec::Factor(f)) => {
                    p.push(format!(
                        "{path}.scale: must be a finite non-zero number, got {f}"
                    ));
                    Some(1.0)
                }
                Some(ScaleSpec::Word(w)) if w == "unknown" => None,
                Some(ScaleSpec::Word(w)) => {
                    p.push(format!(
                        "{path}.scale: '{w}' is not a number or \"unknown\""
                    ));
                    Some(1.0)
                }
            };
            out.push(ChannelColumn {
                channel: raw.id,
                column,
                scale,
                to_si: scale.unwrap_or(1.0) * ch.scale_to_si,
            });
        }
        if time_column == ColumnRef::Index(0) {
            p.push("import.time_column: columns are numbered from 1".into());
        }
        for (i, (path, r)) in refs.iter().enumerate() {
            if let Some((other, _)) = refs[..i].iter().find(|(_, o)| o == r) {
                p.push(format!("{path}: {r} is already {other}"));
            }
        }
        if !p.is_empty() {
            return Err(p);
        }
        Ok(ImportConfig {
            time_column,
            time_format,
            file_time_format: sec.file_time_format,
            separator,
            header,
            temperature_column: sec.temperature_column,
            channels: out,
        })
    }

    /// Read a site file and its import settings.
    pub fn load(
        path: impl AsRef<std::path::Path>,
    ) -> Result<(crate::config::Config, ImportConfig), ConfigError> {
        let path = path.as_ref();
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: origin.clone(),
            source,
        })?;
        Self::from_toml(&text, &origin)
    }

    /// Parse site-file text and its import settings; `origin` names it in errors.
    pub fn from_toml(
        text: &str,
        origin: &str,
    ) -> Result<(crate::config::Config, ImportConfig), ConfigError> {
        let config = crate::config::Config::from_toml(text, origin)?;
        let raw: SiteFile = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_string(),
            message: e.to_string(),
        })?;
        let cfg =
            Self::build(&raw, &config.site.channels).map_err(|problems| ConfigError::Invalid {
                path: origin.to_string(),
                problems,
            })?;
        Ok((config, cfg))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = include_str!("../../../../config/default.toml");

    #[test]
    fn default_mapping_is_the_columns_after_the_time() {
        let (config, cfg) = ImportConfig::from_toml(BASE, "default").unwrap();
        let site = config.site;
        assert_eq!(cfg.time_column, ColumnRef::Index(1));
        assert_eq!(cfg.time_format, TimeFormat::Seconds);
        for (k, c) in cfg.channels.iter().enumerate() {
            assert_eq!(c.channel, site.channels[k].id);
            assert_eq!(c.column, ColumnRef::Index(k + 2));
            assert_eq!(c.scale, Some(1.0));
            assert_eq!(c.to_si, site.channels[k].scale_to_si);
        }
    }

    #[test]
    fn columns_scales_and_problems() {
        // Channel 1 by name with an unknown scale, channel 2 at column 3 with 0.5 logger units.
        let mut text = BASE.to_string();
        let first = text.find("[[channel]]").unwrap();
        let mut body = String::new();
        for (k, part) in text[first..].split("[[channel]]").skip(1).enumerate() {
            let extra = match k {
                0 => "column = \"CH1\"\nscale = \"unknown\"\n".to_string(),
                1 => "column = 3\nscale = 0.5\n".to_string(),
                k => format!("column = {}\n", k + 3),
            };
            body.push_str(&format!(
                "[[channel]]\n{extra}{}",
                part.trim_start_matches('\n')
            ));
        }
        text.truncate(first);
        text.push_str(&body);
        text.push_str("\n[import]\ntime_format = \"unix_s\"\ntemperature_column = \"T\"\n");
        let (config, cfg) = ImportConfig::from_toml(&text, "mapped").unwrap();
        let site = config.site;
        assert_eq!(cfg.channels[0].column, ColumnRef::Name("CH1".into()));
        assert_eq!(cfg.channels[0].scale, None);
        assert_eq!(cfg.channels[0].to_si, site.channels[0].scale_to_si);
        assert_eq!(cfg.channels[1].scale, Some(0.5));
        assert_eq!(cfg.channels[1].to_si, 0.5 * site.channels[1].scale_to_si);
        assert_eq!(cfg.temperature_column, Some(ColumnRef::Name("T".into())));

        // The same column twice, a bad format and separator: all named at once.
        let bad = text.replace("column = 5\n", "column = 3\n").replace(
            "time_format = \"unix_s\"",
            "time_format = \"%Y-%m\"\nseparator = \"pipe\"",
        );
        let err = ImportConfig::from_toml(&bad, "bad")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("channel[2] (id 3).column: column 3 is already channel[1]"),
            "{err}"
        );
        assert!(
            err.contains("import.time_format: '%Y-%m' lacks %d"),
            "{err}"
        );
        assert!(
            err.contains("import.separator: unknown separator 'pipe'"),
            "{err}"
        );
        // The site file's own validation reports them too.
        assert!(crate::config::Config::from_toml(&bad, "bad").is_err());
    }
}
