//! `--set SECTION.KEY=VALUE`: one override applied to a parsed config before it is checked.

/// Sets `SECTION.KEY` in a parsed TOML document from `SECTION.KEY=VALUE`.
pub(super) fn apply_override(doc: &mut toml::Value, item: &str) -> Result<(), String> {
    let (key, raw) = item
        .split_once('=')
        .ok_or_else(|| format!("override {item:?} is not SECTION.KEY=VALUE"))?;
    let (section, field) = key
        .trim()
        .split_once('.')
        .ok_or_else(|| format!("override key {key:?} is not SECTION.KEY"))?;
    let raw = raw.trim();
    let value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()));
    let table = doc
        .as_table_mut()
        .ok_or("config is not a table")?
        .entry(section.to_string())
        .or_insert_with(|| toml::Value::Table(Default::default()));
    table
        .as_table_mut()
        .ok_or_else(|| format!("{section} is not a section"))?
        .insert(field.to_string(), value);
    Ok(())
}
