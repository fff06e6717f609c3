//! Mutations of a TOML document for the property tests of the scenario loader and the bridge's
//! config (issue 14): one field replaced by an arbitrary value (NaN, ±inf, 1e308, extreme
//! integers, strings, arrays, tables), deleted, or an unknown key added.
#![allow(dead_code)]

use proptest::prelude::*;

/// Every path to a leaf (a non-table value) and every table, as key lists.
pub fn paths(t: &toml::Table, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    for (k, v) in t {
        prefix.push(k.clone());
        out.push(prefix.clone());
        match v {
            toml::Value::Table(sub) => paths(sub, prefix, out),
            toml::Value::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    if let toml::Value::Table(sub) = item {
                        prefix.push(format!("#{i}"));
                        paths(sub, prefix, out);
                        prefix.pop();
                    }
                }
            }
            _ => {}
        }
        prefix.pop();
    }
}

pub fn slot<'a>(t: &'a mut toml::Table, path: &[String]) -> Option<&'a mut toml::Table> {
    let mut cur = t;
    let mut i = 0;
    while i + 1 < path.len() {
        let v = cur.get_mut(&path[i])?;
        cur = match v {
            toml::Value::Table(sub) => sub,
            toml::Value::Array(items) => {
                let k: usize = path.get(i + 1)?.strip_prefix('#')?.parse().ok()?;
                i += 1;
                match items.get_mut(k)? {
                    toml::Value::Table(sub) => sub,
                    _ => return None,
                }
            }
            _ => return None,
        };
        i += 1;
    }
    Some(cur)
}

fn float() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-0.0),
        Just(1e308),
        Just(-1e308),
        Just(1e-308),
        Just(f64::MIN_POSITIVE / 4.0),
        -1e3..1e3f64,
        -1.0..1.0f64,
        any::<f64>(),
    ]
}

fn int() -> impl Strategy<Value = i64> {
    prop_oneof![
        Just(0i64),
        Just(-1),
        Just(i64::MAX),
        Just(i64::MIN),
        Just(u32::MAX as i64),
        Just(u32::MAX as i64 + 1),
        Just(u16::MAX as i64 + 1),
        -10..100i64,
        any::<i64>(),
    ]
}

pub fn value() -> impl Strategy<Value = toml::Value> {
    let leaf = prop_oneof![
        float().prop_map(toml::Value::Float),
        int().prop_map(toml::Value::Integer),
        any::<bool>().prop_map(toml::Value::Boolean),
        "[a-z_0-9 ]{0,12}".prop_map(toml::Value::String),
        Just(toml::Value::String("radial".into())),
        Just(toml::Value::String("curve".into())),
        Just(toml::Value::String("abstraction".into())),
        Just(toml::Value::String("estimator".into())),
    ];
    leaf.prop_recursive(2, 8, 4, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..4).prop_map(toml::Value::Array),
            prop::collection::btree_map("[a-z_]{1,6}", inner, 0..3)
                .prop_map(|m| toml::Value::Table(m.into_iter().collect())),
        ]
    })
}

#[derive(Debug, Clone)]
pub enum Edit {
    Replace(toml::Value),
    /// A value of the field's own type (its elements' type for an array, which may also
    /// change length): what reaches the validator rather than the parser.
    SameType(Typed),
    Delete,
    AddKey(String, toml::Value),
}

/// One candidate of each type; [`Edit::SameType`] takes the one that fits.
#[derive(Debug, Clone)]
pub struct Typed {
    pub float: f64,
    pub int: i64,
    pub string: String,
    pub boolean: bool,
    pub element: prop::sample::Index,
    pub length: usize,
}

impl Typed {
    fn like(&self, v: &toml::Value) -> toml::Value {
        match v {
            toml::Value::Float(_) => toml::Value::Float(self.float),
            toml::Value::Integer(_) => toml::Value::Integer(self.int),
            toml::Value::String(_) => toml::Value::String(self.string.clone()),
            toml::Value::Boolean(_) => toml::Value::Boolean(self.boolean),
            toml::Value::Array(items) if !items.is_empty() => {
                let mut items = items.clone();
                let k = self.element.index(items.len());
                items[k] = self.like(&items[k]);
                items.resize(self.length.max(1).min(items.len() + 2), items[k].clone());
                toml::Value::Array(items)
            }
            other => other.clone(),
        }
    }
}

fn typed() -> impl Strategy<Value = Typed> {
    (
        float(),
        int(),
        "[a-z_0-9]{0,10}",
        any::<bool>(),
        any::<prop::sample::Index>(),
        0..6usize,
    )
        .prop_map(|(float, int, string, boolean, element, length)| Typed {
            float,
            int,
            string,
            boolean,
            element,
            length,
        })
}

pub fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        8 => typed().prop_map(Edit::SameType),
        3 => value().prop_map(Edit::Replace),
        2 => Just(Edit::Delete),
        1 => ("[a-z_]{1,8}", value()).prop_map(|(k, v)| Edit::AddKey(k, v)),
    ]
}

/// `table` with the edit applied at path number `at` (over [`paths`]), as TOML text.
pub fn mutate(table: &toml::Table, at: prop::sample::Index, e: Edit) -> String {
    let mut all = Vec::new();
    paths(table, &mut Vec::new(), &mut all);
    let mut t = table.clone();
    if all.is_empty() {
        return toml::to_string(&t).unwrap_or_default();
    }
    let p = &all[at.index(all.len())];
    if let Some(parent) = slot(&mut t, p) {
        let key = p.last().unwrap();
        match e {
            Edit::Replace(v) => {
                parent.insert(key.clone(), v);
            }
            Edit::SameType(t) => {
                if let Some(old) = parent.get(key) {
                    let v = t.like(old);
                    parent.insert(key.clone(), v);
                }
            }
            Edit::Delete => {
                parent.remove(key);
            }
            Edit::AddKey(k, v) => {
                parent.insert(k, v);
            }
        }
    }
    toml::to_string(&t).unwrap_or_default()
}
