//! Test support: the `[field]` table of the workspace's `test` preset (the CI-sized field).

pub mod scene;

use nevstereo_field::FieldConfig;

/// The `test` preset's field configuration.
pub fn test_preset() -> FieldConfig {
    let t: toml::Table = toml::from_str(include_str!("../../../../presets/test.toml")).expect("presets/test.toml");
    let c: FieldConfig = t["field"].clone().try_into().expect("the test preset's [field] table");
    c.validate().expect("the test preset validates");
    c
}
