//! `docs/config.md`, generated from the config types: their JSON schema
//! (`schemars`, which reads the doc comments and serde attributes) gives
//! every key, its type and its description; the types' defaults and the
//! shipped `configs/track.toml` give the values. A test keeps the file in step
//! with the code.

use std::fmt::Write as _;

use serde_json::Value;

use crate::track::{JobConfig, TRACK_TOML};

/// The markdown of `docs/config.md`.
pub fn markdown() -> String {
    let schema = schemars::schema_for!(JobConfig);
    let root = schema.as_value();
    let defaults: Value =
        toml::from_str::<JobConfig>("").ok().and_then(|c| serde_json::to_value(c).ok()).unwrap_or(Value::Null);
    let shipped: Value = toml::from_str::<toml::Value>(TRACK_TOML)
        .ok()
        .and_then(|v| serde_json::to_value(v).ok())
        .unwrap_or(Value::Null);
    let mut out = String::from(
        "# Configuration reference\n\n\
         <!-- Generated from the config types (`beadtrack config-reference`; a test checks it, `BEADTRACK_BLESS=1 cargo test -p beadtrack-cli config_doc` rewrites it); do not edit. -->\n\n\
         One TOML file configures `beadtrack track` and `beadtrack eval` (`--config FILE`); its `[detect]` section \
         alone, without the `detect.` prefix, is the detection config of `beadtrack detect --config FILE`. Every \
         section and key may be left out: it then takes the default below. Unknown keys are an error, so a typo \
         cannot pass unnoticed. Commented starting points: `beadtrack --show-default-config track` (the job config, \
         `configs/track.toml`) and `beadtrack --show-default-config` (the detection config, `configs/default.toml`). \
         Lengths are in mm, angles in degrees, times in seconds, image sizes in pixels.\n\n\
         The **default** column is the type's default. The **track.toml** column is the value of the shipped job \
         config where it differs: `track` and `eval` lay a `--config` file over `configs/track.toml`, so a key the \
         file leaves out takes the track.toml value, or else the default. `detect --config` starts from the \
         defaults.\n",
    );
    section(&mut out, root, root, "", &defaults, &shipped, 2);
    out
}

/// Resolves a `$ref` into `$defs`.
fn resolve<'a>(root: &'a Value, s: &'a Value) -> &'a Value {
    match s.get("$ref").and_then(Value::as_str).and_then(|r| r.strip_prefix("#/$defs/")) {
        Some(name) => root.get("$defs").and_then(|d| d.get(name)).map_or(s, |t| resolve(root, t)),
        None => s,
    }
}

/// The schema without its `null` alternative (an `Option`), and whether it had one.
fn non_null<'a>(root: &'a Value, s: &'a Value) -> (&'a Value, bool) {
    let s = resolve(root, s);
    if let Some(any) = s.get("anyOf").and_then(Value::as_array) {
        let rest: Vec<&Value> = any.iter().filter(|v| v.get("type") != Some(&Value::from("null"))).collect();
        if rest.len() == 1 && any.len() == 2 {
            return (resolve(root, rest[0]), true);
        }
    }
    (s, false)
}

fn is_table(s: &Value) -> bool {
    s.get("properties").is_some()
}

/// Enum variants: (value, description).
fn variants(root: &Value, s: &Value) -> Option<Vec<(String, String)>> {
    if let Some(e) = s.get("enum").and_then(Value::as_array) {
        return Some(e.iter().map(|v| (toml_value(v), String::new())).collect());
    }
    let alts = s.get("oneOf").or_else(|| s.get("anyOf")).and_then(Value::as_array)?;
    let mut out = Vec::new();
    for a in alts {
        let a = resolve(root, a);
        let desc = one_line(a.get("description").and_then(Value::as_str).unwrap_or(""));
        if let Some(c) = a.get("const") {
            out.push((toml_value(c), desc));
        } else if let Some(e) = a.get("enum").and_then(Value::as_array) {
            for v in e {
                out.push((toml_value(v), desc.clone()));
            }
        } else if let Some(props) = a.get("properties").and_then(Value::as_object) {
            // An internally tagged variant (`{ rule = "otsu", scale = … }`),
            // or an externally tagged one with data (`{ name = … }`).
            let tag = props.iter().find_map(|(k, v)| v.get("const").map(|c| format!("{k} = {}", toml_value(c))));
            let rest: Vec<String> =
                props.iter().filter(|(_, v)| v.get("const").is_none()).map(|(k, _)| format!("{k} = …")).collect();
            let fields: Vec<String> = tag.into_iter().chain(rest).collect();
            out.push((format!("{{ {} }}", fields.join(", ")), desc));
        } else {
            return None;
        }
    }
    Some(out)
}

fn type_name(root: &Value, s: &Value) -> String {
    let (s, optional) = non_null(root, s);
    let base = if variants(root, s).is_some() {
        "enum".to_string()
    } else {
        match s.get("type") {
            Some(Value::String(t)) if t == "array" => {
                let item = s.get("items").map(|i| type_name(root, i)).unwrap_or_else(|| "value".into());
                match (s.get("minItems"), s.get("maxItems")) {
                    (Some(a), Some(b)) if a == b => format!("[{item}; {a}]"),
                    _ => format!("[{item}]"),
                }
            }
            Some(Value::String(t)) if t == "number" => "float".into(),
            Some(Value::String(t)) => t.clone(),
            Some(Value::Array(ts)) => {
                ts.iter().filter_map(Value::as_str).filter(|t| *t != "null").collect::<Vec<_>>().join(" or ")
            }
            _ if is_table(s) => "table".into(),
            _ => "value".into(),
        }
    };
    let nullable = optional || matches!(s.get("type"), Some(Value::Array(ts)) if ts.iter().any(|t| t == "null"));
    if nullable { format!("{base} (optional)") } else { base }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ").replace('|', "\\|")
}

fn toml_value(v: &Value) -> String {
    match v {
        Value::Null => "none".into(),
        Value::String(s) => format!("\"{s}\""),
        Value::Array(a) => format!("[{}]", a.iter().map(toml_value).collect::<Vec<_>>().join(", ")),
        Value::Object(o) => format!(
            "{{ {} }}",
            o.iter().map(|(k, v)| format!("{k} = {}", toml_value(v))).collect::<Vec<_>>().join(", ")
        ),
        v => v.to_string(),
    }
}

fn cell(v: Option<&Value>) -> String {
    match v {
        None => String::new(),
        Some(v) => format!("`{}`", toml_value(v).replace('|', "\\|")),
    }
}

fn section(out: &mut String, root: &Value, s: &Value, path: &str, defaults: &Value, shipped: &Value, depth: usize) {
    let s = non_null(root, s).0;
    let Some(props) = s.get("properties").and_then(Value::as_object) else { return };
    let mut keys: Vec<(&String, &Value)> = Vec::new();
    let mut tables: Vec<(&String, &Value)> = Vec::new();
    for (k, v) in props {
        let (inner, _) = non_null(root, v);
        let array_of_tables = inner.get("type") == Some(&Value::from("array"))
            && inner.get("items").is_some_and(|i| is_table(non_null(root, i).0));
        if is_table(inner) || array_of_tables { tables.push((k, v)) } else { keys.push((k, v)) }
    }
    if !keys.is_empty() {
        let _ = writeln!(out, "\n| key | type | default | track.toml | description |\n|---|---|---|---|---|");
        for (k, v) in keys {
            let (inner, _) = non_null(root, v);
            let mut desc = one_line(
                v.get("description").or_else(|| inner.get("description")).and_then(Value::as_str).unwrap_or(""),
            );
            if let Some(vs) = variants(root, inner) {
                let list: Vec<String> = vs
                    .iter()
                    .map(|(v, d)| {
                        let d = d.trim_end_matches('.');
                        if d.is_empty() { format!("`{v}`") } else { format!("`{v}`: {d}") }
                    })
                    .collect();
                let _ = write!(desc, "{}One of: {}.", if desc.is_empty() { "" } else { " " }, list.join("; "));
            }
            let def = defaults.get(k.as_str());
            let ship = shipped.get(k.as_str()).filter(|s| Some(*s) != def);
            let _ = writeln!(
                out,
                "| `{k}` | {} | {} | {} | {desc} |",
                type_name(root, v).replace('|', "\\|"),
                cell(def),
                cell(ship)
            );
        }
    }
    for (k, v) in tables {
        let (inner, _) = non_null(root, v);
        let full = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
        let desc =
            one_line(v.get("description").or_else(|| inner.get("description")).and_then(Value::as_str).unwrap_or(""));
        let hashes = "#".repeat(depth.min(6));
        if inner.get("type") == Some(&Value::from("array")) {
            let _ = writeln!(out, "\n{hashes} `[[{full}]]`\n\n{desc} An array of tables, one per entry.");
            if let Some(item) = inner.get("items") {
                // The entries' defaults are in the line above; a key left out of an entry is an error unless defaulted.
                let d = Value::Null;
                let _ = writeln!(out, "\nDefault: `{}`.", defaults.get(k.as_str()).map(toml_value).unwrap_or_default());
                section(out, root, item, &full, &d, &Value::Null, depth + 1);
            }
        } else {
            let _ = writeln!(out, "\n{hashes} `[{full}]`\n\n{desc}");
            section(
                out,
                root,
                inner,
                &full,
                defaults.get(k.as_str()).unwrap_or(&Value::Null),
                shipped.get(k.as_str()).unwrap_or(&Value::Null),
                depth + 1,
            );
        }
    }
}

/// The full job config, commented, with the values `track` and `eval` use
/// without `--config` (configs/track.toml over the defaults): what
/// `beadtrack --show-default-config track` prints.
pub fn commented_job_toml() -> String {
    let schema = schemars::schema_for!(JobConfig);
    let root = schema.as_value();
    let values: Value =
        crate::track::JobConfig::load(None).ok().and_then(|c| serde_json::to_value(c).ok()).unwrap_or(Value::Null);
    let mut out = String::from(
        "# beadtrack job config (track, eval): every key, with the value used when no\n\
         # --config is given (configs/track.toml over the built-in defaults).\n\
         # A --config file is laid over configs/track.toml: keep only what you change.\n\
         # Lengths in mm, angles in degrees, times in s, image sizes in px.\n\
         # Every key is described in docs/config.md (`beadtrack config-reference`).\n\
         #\n\
         #   beadtrack --show-default-config track > job.toml\n\
         #   beadtrack track --config job.toml --report\n",
    );
    toml_section(&mut out, root, root, "", &values, false);
    out
}

/// `# `-prefixed lines of at most 78 characters.
fn comment(out: &mut String, text: &str) {
    let mut line = String::from("#");
    for word in text.split_whitespace() {
        if line.len() + 1 + word.len() > 78 && line.len() > 1 {
            out.push_str(&line);
            out.push('\n');
            line = String::from("#");
        }
        line.push(' ');
        line.push_str(word);
    }
    if line.len() > 1 {
        out.push_str(&line);
        out.push('\n');
    }
}

fn toml_section(out: &mut String, root: &Value, s: &Value, path: &str, values: &Value, off: bool) {
    let s = non_null(root, s).0;
    let Some(props) = s.get("properties").and_then(Value::as_object) else { return };
    let hash = if off { "# " } else { "" };
    let mut tables = Vec::new();
    for (k, v) in props {
        let (inner, _) = non_null(root, v);
        let array_of_tables = inner.get("type") == Some(&Value::from("array"))
            && inner.get("items").is_some_and(|i| is_table(non_null(root, i).0));
        if is_table(inner) || array_of_tables {
            tables.push((k, v, array_of_tables));
            continue;
        }
        let desc = v.get("description").or_else(|| inner.get("description")).and_then(Value::as_str).unwrap_or("");
        let mut text = desc.to_string();
        if let Some(vs) = variants(root, inner) {
            let list: Vec<String> = vs.iter().map(|(v, _)| v.clone()).collect();
            text.push_str(&format!(" One of: {}.", list.join(", ")));
        }
        out.push('\n');
        comment(out, &text);
        match values.get(k.as_str()) {
            Some(v) if !v.is_null() && !off => {
                let _ = writeln!(out, "{k} = {}", toml_value(v));
            }
            _ => {
                let _ = writeln!(out, "# {k} =");
            }
        }
    }
    for (k, v, array) in tables {
        let (inner, _) = non_null(root, v);
        let full = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
        let desc = v.get("description").or_else(|| inner.get("description")).and_then(Value::as_str).unwrap_or("");
        let val = values.get(k.as_str()).unwrap_or(&Value::Null);
        if array {
            let item = inner.get("items").unwrap_or(&Value::Null);
            let entries = val.as_array().cloned().unwrap_or_default();
            out.push('\n');
            comment(out, &format!("[[{full}]]: {desc}"));
            for e in &entries {
                let _ = writeln!(out, "\n{hash}[[{full}]]");
                toml_section(out, root, item, &full, e, off);
            }
        } else {
            let unset = off || val.is_null();
            out.push('\n');
            comment(out, desc);
            if unset && !off {
                comment(out, "Not set; uncomment and fill in to set it.");
            }
            let _ = writeln!(out, "{}[{full}]", if unset { "# " } else { "" });
            toml_section(out, root, inner, &full, val, unset);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_doc_is_up_to_date() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/config.md");
        let want = markdown();
        if std::env::var_os("BEADTRACK_BLESS").is_some() {
            std::fs::write(path, &want).unwrap();
        }
        let have = std::fs::read_to_string(path).unwrap_or_default();
        assert!(
            have == want,
            "docs/config.md is out of date with the config types: run `BEADTRACK_BLESS=1 cargo test -p beadtrack-cli config_doc`"
        );
    }

    #[test]
    fn the_commented_job_config_is_the_config_track_uses() {
        let text = commented_job_toml();
        let parsed: JobConfig = toml::from_str(&text).unwrap();
        assert_eq!(parsed, JobConfig::load(None).unwrap());
        // Every key line has a comment above it.
        let lines: Vec<&str> = text.lines().collect();
        for (i, l) in lines.iter().enumerate() {
            if l.contains(" = ") && !l.starts_with('#') {
                assert!(lines[i - 1].starts_with('#'), "no comment above {l:?}");
            }
        }
        for section in
            ["[detect.crop]", "[tracker]", "[beadtrack.filter]", "[robot.safety]", "[robot.cell]", "# [calibration]"]
        {
            assert!(text.contains(&format!("\n{section}\n")), "{section}");
        }
    }

    #[test]
    fn every_key_of_the_shipped_configs_is_documented() {
        let doc = markdown();
        fn walk(v: &toml::Value, path: &str, doc: &str) {
            if let toml::Value::Table(t) = v {
                for (k, v) in t {
                    let full = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                    match v {
                        // A table is a section, or a key whose value is an inline table (a tagged enum).
                        toml::Value::Table(_) if doc.contains(&format!("| `{k}` | enum")) => {}
                        toml::Value::Table(_) => {
                            assert!(doc.contains(&format!("`[{full}]`")), "section [{full}] not documented");
                            walk(v, &full, doc);
                        }
                        _ => assert!(
                            doc.contains(&format!("| `{k}` |")) || doc.contains(&format!("`[[{full}]]`")),
                            "key {full} not documented"
                        ),
                    }
                }
            }
        }
        walk(&toml::from_str(TRACK_TOML).unwrap(), "", &doc);
        let detect: toml::Value = toml::from_str(crate::DEFAULT_CONFIG_TOML).unwrap();
        walk(&toml::Value::Table(toml::map::Map::from_iter([("detect".to_string(), detect)])), "", &doc);
        // Descriptions come from the doc comments.
        assert!(doc.contains("Size of one pixel on the plate (mm)."));
    }
}
