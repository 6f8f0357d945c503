//! The fit options as a form, generated from the options' own typed schema (the one the API
//! document publishes, from the same derives): every option with its description, its unit (in its name and text)
//! and its default, so the page and the API can never disagree about what may be set.

use std::sync::LazyLock;

use serde_json::{Map, Value};

use crate::domain::fit::Model;
use crate::issue::Issue;

/// The options' schemas by name (the ones the API document publishes), built once from their
/// `ToSchema` derives.
static SCHEMAS: LazyLock<Value> = LazyLock::new(|| {
    use utoipa::ToSchema;
    let mut schemas = Vec::new();
    crate::domain::fit::FitOptions::schemas(&mut schemas);
    let named: Map<String, Value> = schemas
        .into_iter()
        .filter_map(|(name, schema)| Some((name, serde_json::to_value(schema).ok()?)))
        .collect();
    Value::Object(named)
});

/// The hidden field that says the options' inputs were on the submitted form.
pub const MARKER: &str = "options_form";

/// What an option's input takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// A checkbox.
    Bool,
    /// A real number; `optional` when empty means "estimate it" (a `null` default).
    Number {
        /// Empty is allowed and means the server's choice.
        optional: bool,
    },
    /// A whole number.
    Integer {
        /// Empty is allowed and means the server's choice.
        optional: bool,
    },
}

/// One option of a model, as a form field.
#[derive(Debug, Clone)]
pub struct OptionField {
    /// Dotted path in the options object, e.g. `turning_points.sg_window_fraction`.
    pub path: String,
    /// Its input.
    pub kind: FieldKind,
    /// Its default as JSON (`null` for "estimated").
    pub default: Value,
    /// What it means, with its unit.
    pub description: String,
}

impl OptionField {
    /// The form field's name: `options.` and the path, as the API names its problems.
    pub fn name(&self) -> String {
        format!("options.{}", self.path)
    }

    /// An HTML id for the input (dots are awkward in CSS selectors).
    pub fn id(&self) -> String {
        format!("options-{}", self.path.replace('.', "-"))
    }
}

fn schema_name(model: Model) -> &'static str {
    match model {
        Model::Pendulum => "PendulumOptions",
        Model::DrumCoastdown => "DrumSettings",
        Model::VehicleCoastdown => "VehicleOptions",
    }
}

fn component(name: &str) -> Option<&'static Value> {
    SCHEMAS.get(name)
}

/// The schema a property refers to (`$ref`, or a one-element `oneOf`/`allOf` around one).
fn referenced(property: &Value) -> Option<&'static Value> {
    let reference = property.get("$ref").or_else(|| {
        ["oneOf", "allOf"]
            .iter()
            .filter_map(|key| property.get(key)?.as_array()?.first()?.get("$ref"))
            .next()
    })?;
    component(reference.as_str()?.strip_prefix("#/components/schemas/")?)
}

fn kind_of(property: &Value) -> Option<FieldKind> {
    let types: Vec<&str> = match property.get("type")? {
        Value::String(t) => vec![t.as_str()],
        Value::Array(list) => list.iter().filter_map(Value::as_str).collect(),
        _ => return None,
    };
    let optional = types.contains(&"null");
    if types.contains(&"boolean") {
        Some(FieldKind::Bool)
    } else if types.contains(&"integer") {
        Some(FieldKind::Integer { optional })
    } else if types.contains(&"number") {
        Some(FieldKind::Number { optional })
    } else {
        None
    }
}

fn collect(schema: &Value, prefix: &str, out: &mut Vec<OptionField>) {
    let Some(properties) = schema.get("properties").and_then(Value::as_object) else {
        return;
    };
    for (name, property) in properties {
        let path = format!("{prefix}{name}");
        if let Some(nested) = referenced(property) {
            collect(nested, &format!("{path}."), out);
            continue;
        }
        let Some(kind) = kind_of(property) else {
            continue;
        };
        out.push(OptionField {
            path,
            kind,
            default: property.get("default").cloned().unwrap_or(Value::Null),
            description: property
                .get("description")
                .and_then(Value::as_str)
                .unwrap_or_default()
                .replace('\n', " "),
        });
    }
}

/// The options of `model` a client may set, in the schema's order, nested ones by their
/// dotted path.
pub fn fields(model: Model) -> Vec<OptionField> {
    let mut out = Vec::new();
    if let Some(schema) = component(schema_name(model)) {
        collect(schema, "", &mut out);
    }
    out
}

/// The options object a submitted form asks for: only the fields that differ from an empty
/// input (an empty number keeps the default; an unticked box is `false`). Each unreadable
/// value is a problem naming its `options.<path>` field, as the API's own checks do.
///
/// A form without the `options_form` marker (a bare "make the default fit" button) asks for
/// the defaults: its missing checkboxes are not "unticked".
pub fn read(model: Model, values: &[(String, String)]) -> (Value, Vec<Issue>) {
    let mut options = Map::new();
    let mut issues = Vec::new();
    if !values.iter().any(|(k, _)| k == MARKER) {
        return (Value::Object(options), issues);
    }
    let given = |name: &str| {
        values
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.trim())
    };
    for field in fields(model) {
        let name = field.name();
        let value = match (field.kind, given(&name)) {
            (FieldKind::Bool, text) => Some(Value::Bool(text.is_some_and(|t| !t.is_empty()))),
            (_, None | Some("")) => None,
            (FieldKind::Number { .. }, Some(text)) => match text.parse::<f64>() {
                Ok(v) if v.is_finite() => serde_json::Number::from_f64(v).map(Value::Number),
                _ => {
                    issues.push(Issue::field(&name, format!("'{text}' is not a number")));
                    None
                }
            },
            (FieldKind::Integer { .. }, Some(text)) => match text.parse::<u64>() {
                Ok(v) => Some(Value::from(v)),
                Err(_) => {
                    issues.push(Issue::field(
                        &name,
                        format!("'{text}' is not a whole number"),
                    ));
                    None
                }
            },
        };
        if let Some(value) = value {
            insert(&mut options, &field.path, value);
        }
    }
    (Value::Object(options), issues)
}

fn insert(object: &mut Map<String, Value>, path: &str, value: Value) {
    match path.split_once('.') {
        None => {
            object.insert(path.to_owned(), value);
        }
        Some((head, rest)) => {
            let child = object
                .entry(head.to_owned())
                .or_insert_with(|| Value::Object(Map::new()));
            if let Value::Object(child) = child {
                insert(child, rest, value);
            }
        }
    }
}

/// The text an input starts with: the submitted value, else the default (empty for "estimated").
pub fn shown_value(field: &OptionField, values: &[(String, String)], submitted: bool) -> String {
    let name = field.name();
    if submitted {
        return values
            .iter()
            .find(|(k, _)| *k == name)
            .map(|(_, v)| v.clone())
            .unwrap_or_default();
    }
    match &field.default {
        Value::Null => String::new(),
        Value::Bool(b) => if *b { "true" } else { "" }.to_owned(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_model_has_its_options_with_defaults_and_descriptions() {
        for model in Model::ALL {
            let fields = fields(model);
            assert!(fields.len() >= 4, "{model:?}: {fields:?}");
            assert!(
                fields.iter().all(|f| !f.description.is_empty()),
                "{model:?}"
            );
        }
        let pendulum = fields(Model::Pendulum);
        let sg = pendulum
            .iter()
            .find(|f| f.path == "turning_points.sg_window_fraction")
            .expect("nested options are listed by their dotted path");
        assert_eq!(sg.kind, FieldKind::Number { optional: false });
        let l_cp = pendulum
            .iter()
            .find(|f| f.path == "contact_patch_m")
            .expect("contact_patch_m");
        assert_eq!(l_cp.kind, FieldKind::Number { optional: true });
        assert_eq!(l_cp.default, Value::Null);
    }

    #[test]
    fn a_submitted_form_becomes_the_options_the_api_reads() {
        let values = vec![
            (MARKER.to_owned(), "1".to_owned()),
            ("options.contact_patch_m".to_owned(), "0.22".to_owned()),
            ("options.viscous".to_owned(), "true".to_owned()),
            (
                "options.turning_points.sg_window_fraction".to_owned(),
                "0.04".to_owned(),
            ),
            ("options.min_half_swings".to_owned(), "eight".to_owned()),
        ];
        let (options, issues) = read(Model::Pendulum, &values);
        assert_eq!(options["contact_patch_m"], 0.22);
        assert_eq!(options["viscous"], true);
        assert_eq!(options["turning_points"]["sg_window_fraction"], 0.04);
        assert!(
            options.get("noise_sigma_rad").is_none(),
            "empty keeps the default"
        );
        assert_eq!(issues.len(), 1);
        assert_eq!(issues[0].field.as_deref(), Some("options.min_half_swings"));
        // What the form produces, the API accepts.
        let clean: Vec<_> = values.into_iter().take(4).collect();
        let (options, issues) = read(Model::Pendulum, &clean);
        assert!(issues.is_empty());
        assert!(crate::domain::fit::FitOptions::parse(Model::Pendulum, Some(&options)).is_ok());
        // Without the marker (a bare button): the defaults, whatever the boxes.
        let (options, _) = read(Model::DrumCoastdown, &[]);
        assert_eq!(options, serde_json::json!({}));
    }
}
