//! `examples/pipeline.toml` is complete and true: it parses to the
//! defaults, it names every key the defaults have, and its commented-out
//! optional keys are keys too (uncommented, the file still parses and
//! validates).

use skelstream_runtime::PipelineConfig;

const EXAMPLE: &str = include_str!("../../../examples/pipeline.toml");

/// Every dotted key of a TOML table (`source.background.learning_rate`).
fn keys(v: &toml::Value, path: &str, out: &mut Vec<String>) {
    if let toml::Value::Table(t) = v {
        for (k, v) in t {
            let p = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            if v.is_table() {
                keys(v, &p, out);
            } else {
                out.push(p);
            }
        }
    }
}

#[test]
fn the_example_config_is_the_defaults_with_every_key() {
    let parsed = PipelineConfig::from_toml(EXAMPLE).expect("the example parses");
    assert_eq!(
        parsed,
        PipelineConfig::default(),
        "the example's values are the defaults"
    );
    let (mut want, mut have) = (Vec::new(), Vec::new());
    keys(
        &toml::from_str(&PipelineConfig::default().to_toml()).unwrap(),
        "",
        &mut want,
    );
    keys(&toml::from_str(EXAMPLE).unwrap(), "", &mut have);
    let missing: Vec<&String> = want.iter().filter(|k| !have.contains(k)).collect();
    assert!(
        missing.is_empty(),
        "keys missing from examples/pipeline.toml: {missing:?}"
    );
}

#[test]
fn the_example_configs_optional_keys_are_keys() {
    // `# key = value` and `# [table]` lines, uncommented.
    let opened: String = EXAMPLE
        .lines()
        .map(|l| match l.strip_prefix("# ") {
            Some(rest)
                if rest.starts_with('[')
                    || rest.split_once(" = ").is_some_and(|(k, _)| {
                        !k.is_empty() && k.chars().all(|c| c.is_ascii_lowercase() || c == '_')
                    }) =>
            {
                rest.to_string()
            }
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert_ne!(opened, EXAMPLE, "the example shows optional keys");
    let c = PipelineConfig::from_toml(&opened)
        .unwrap_or_else(|e| panic!("the optional keys, uncommented: {e}\n{opened}"));
    assert_ne!(c, PipelineConfig::default());
}
