//! What a YOLO-OBB ONNX file must look like for the edge node's decoder, checked when it is
//! loaded: an image input `(1, 3, H, W)` of fixed size, and the raw OBB head `(1, 4 + nc + 1,
//! N)` (no NMS inside). Ultralytics exports also carry metadata (`task`, `names`, `end2end`);
//! where present it must agree. A detect/segment/pose model, an end-to-end export with NMS
//! inside (`(1, 300, 7)`, which the shape alone would read as 295 classes) or a class count
//! that disagrees with the names is a clear error naming the file, not garbage boxes.

use thiserror::Error;

/// The ultralytics metadata of an ONNX model that the check reads (each absent if the
/// exporter wrote none).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ModelMetadata {
    /// `task`: `obb` for an oriented-box model.
    pub task: Option<String>,
    /// `names`: the class names, a Python dict literal (`{0: 'drone', 1: 'bird'}`).
    pub names: Option<String>,
    /// `end2end`: `True` for an export with NMS inside.
    pub end2end: Option<String>,
}

/// Why a model cannot be used by the edge node.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum ModelShapeError {
    /// The input is not one fixed-size 3-channel image.
    #[error("{model}: input must be (1, 3, H, W) with fixed H, W, found {found:?}")]
    Input {
        /// The model file.
        model: String,
        /// Its input shape.
        found: Vec<i64>,
    },
    /// The output is not a raw OBB head.
    #[error(
        "{model}: output must be the raw OBB head (1, 4 + classes + 1, N) with N anchors, \
         found {found:?}"
    )]
    Output {
        /// The model file.
        model: String,
        /// Its output shape.
        found: Vec<i64>,
    },
    /// An export with NMS inside (end-to-end).
    #[error(
        "{model}: an end-to-end export with NMS inside (output {found:?}); export the raw \
         head instead (ultralytics `export(format=\"onnx\", nms=False)`, end2end off)"
    )]
    EndToEnd {
        /// The model file.
        model: String,
        /// Its output shape.
        found: Vec<i64>,
    },
    /// The metadata names another task.
    #[error("{model}: a `{task}` model, not an oriented-box (`obb`) one")]
    Task {
        /// The model file.
        model: String,
        /// The task it names.
        task: String,
    },
    /// The class names and the output disagree.
    #[error("{model}: its metadata names {names} classes, its output holds {output}")]
    Classes {
        /// The model file.
        model: String,
        /// Classes in the metadata.
        names: usize,
        /// Classes the output shape implies.
        output: usize,
    },
}

/// Checks a model's input and output shapes and metadata; returns the number of classes.
pub fn check_obb_model(
    model: &str,
    input: &[i64],
    output: &[i64],
    meta: &ModelMetadata,
) -> Result<usize, ModelShapeError> {
    let model = model.to_string();
    if !(input.len() == 4 && input[1] == 3 && input[2] > 0 && input[3] > 0) {
        return Err(ModelShapeError::Input {
            model,
            found: input.to_vec(),
        });
    }
    if let Some(task) = meta.task.as_deref().map(str::trim) {
        if !task.eq_ignore_ascii_case("obb") {
            return Err(ModelShapeError::Task {
                model,
                task: task.to_string(),
            });
        }
    }
    let end2end_meta = meta
        .end2end
        .as_deref()
        .is_some_and(|v| v.trim().eq_ignore_ascii_case("true"));
    if output.len() != 3 {
        return Err(ModelShapeError::Output {
            model,
            found: output.to_vec(),
        });
    }
    let (channels, anchors) = (output[1], output[2]);
    // A raw head has far more anchors than channels (8400 against 6 at 640); an end-to-end
    // export has a few hundred detections of 7 values each (box, score, class, angle).
    if end2end_meta || (anchors == 7 && channels > anchors) {
        return Err(ModelShapeError::EndToEnd {
            model,
            found: output.to_vec(),
        });
    }
    if channels < 6 || (anchors > 0 && anchors <= channels) {
        return Err(ModelShapeError::Output {
            model,
            found: output.to_vec(),
        });
    }
    let classes = (channels - 5) as usize;
    if let Some(names) = meta.names.as_deref().and_then(class_names).map(|n| n.len()) {
        if names != classes {
            return Err(ModelShapeError::Classes {
                model,
                names,
                output: classes,
            });
        }
    }
    Ok(classes)
}

/// The class names of a Python dict literal (`{0: 'drone', 1: 'bird'}`) in index order, or
/// `None` if it is not one whose keys are exactly `0..n`.
pub fn class_names(names: &str) -> Option<Vec<String>> {
    let inner = names.trim().strip_prefix('{')?.strip_suffix('}')?;
    let mut entries: Vec<(usize, String)> = Vec::new();
    let (mut key, mut value, mut quote) = (String::new(), None::<String>, None);
    let mut finish = |key: &mut String, value: &mut Option<String>| -> Option<()> {
        if key.trim().is_empty() && value.is_none() {
            return Some(());
        }
        let k = key.trim().trim_end_matches(':').trim().parse().ok()?;
        entries.push((k, value.take()?));
        key.clear();
        Some(())
    };
    for c in inner.chars() {
        match (quote, c) {
            (None, '\'' | '"') => {
                quote = Some(c);
                value = Some(String::new());
            }
            (Some(q), c) if c == q => quote = None,
            (Some(_), c) => value.get_or_insert_with(String::new).push(c),
            (None, ',') => finish(&mut key, &mut value)?,
            (None, c) if value.is_none() => key.push(c),
            (None, c) if c.is_whitespace() => {}
            (None, _) => return None,
        }
    }
    if quote.is_some() {
        return None;
    }
    finish(&mut key, &mut value)?;
    entries.sort_by_key(|e| e.0);
    entries
        .iter()
        .enumerate()
        .all(|(i, e)| e.0 == i)
        .then(|| entries.into_iter().map(|e| e.1).collect())
}

/// The protocol class of each of a model's classes, from its metadata names
/// ([`protocol::ObjectClass::from_name`]); without names (or unreadable ones) every class is
/// `unknown`, which the fusion center fuses by default.
pub fn class_table(meta: &ModelMetadata, classes: usize) -> Vec<protocol::ObjectClass> {
    match meta.names.as_deref().and_then(class_names) {
        Some(names) if names.len() == classes => names
            .iter()
            .map(|n| protocol::ObjectClass::from_name(n))
            .collect(),
        _ => vec![protocol::ObjectClass::Unknown; classes],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const INPUT: [i64; 4] = [1, 3, 640, 640];

    fn meta(task: &str, names: &str) -> ModelMetadata {
        ModelMetadata {
            task: Some(task.into()),
            names: Some(names.into()),
            end2end: None,
        }
    }

    #[test]
    fn the_committed_layout_is_one_class() {
        let none = ModelMetadata::default();
        assert_eq!(check_obb_model("m", &INPUT, &[1, 6, 8400], &none), Ok(1));
        assert_eq!(
            check_obb_model(
                "m",
                &INPUT,
                &[1, 7, 8400],
                &meta("obb", "{0: 'drone', 1: 'bird'}")
            ),
            Ok(2)
        );
        // A dynamic anchor count is accepted.
        assert_eq!(check_obb_model("m", &INPUT, &[1, 6, -1], &none), Ok(1));
    }

    #[test]
    fn an_end_to_end_export_is_refused_not_read_as_295_classes() {
        let none = ModelMetadata::default();
        let err = check_obb_model("e2e.onnx", &INPUT, &[1, 300, 7], &none).unwrap_err();
        assert!(matches!(err, ModelShapeError::EndToEnd { .. }), "{err}");
        assert!(err.to_string().contains("e2e.onnx"), "{err}");
        let flagged = ModelMetadata {
            end2end: Some("True".into()),
            ..ModelMetadata::default()
        };
        assert!(matches!(
            check_obb_model("m", &INPUT, &[1, 6, 8400], &flagged),
            Err(ModelShapeError::EndToEnd { .. })
        ));
    }

    #[test]
    fn other_tasks_and_disagreeing_names_are_refused() {
        // A detect model's head is (1, 4 + nc, N): a 2-class detect head looks like 1-class OBB.
        let err = check_obb_model(
            "det.onnx",
            &INPUT,
            &[1, 6, 8400],
            &meta("detect", "{0: 'a', 1: 'b'}"),
        )
        .unwrap_err();
        assert_eq!(
            err.to_string(),
            "det.onnx: a `detect` model, not an oriented-box (`obb`) one"
        );
        let err = check_obb_model(
            "m",
            &INPUT,
            &[1, 6, 8400],
            &meta("obb", "{0: 'drone', 1: 'bird'}"),
        )
        .unwrap_err();
        assert_eq!(
            err,
            ModelShapeError::Classes {
                model: "m".into(),
                names: 2,
                output: 1
            }
        );
        assert_eq!(
            class_names("{0: 'a:b', 1: \"c\"}").map(|n| n.len()),
            Some(2)
        );
    }

    #[test]
    fn class_names_map_to_protocol_classes() {
        use protocol::ObjectClass::{Bird, Uav, Unknown};
        assert_eq!(
            class_names("{1: 'bird', 0: \"drone, small\", 2: 'kite'}"),
            Some(vec!["drone, small".into(), "bird".into(), "kite".into()])
        );
        assert_eq!(class_names("{0: 'a', 2: 'b'}"), None);
        assert_eq!(class_names("{0: a}"), None);
        assert_eq!(class_names("[0, 1]"), None);
        assert_eq!(class_names("{}"), Some(vec![]));
        let m = meta(
            "obb",
            "{0: 'Drone', 1: 'bird', 2: 'fixed_wing_uav', 3: 'kite'}",
        );
        assert_eq!(class_table(&m, 4), vec![Uav, Bird, Uav, Unknown]);
        // Names that do not fit the output, or none: every class is unknown.
        assert_eq!(class_table(&m, 2), vec![Unknown, Unknown]);
        assert_eq!(class_table(&ModelMetadata::default(), 1), vec![Unknown]);
    }

    #[test]
    fn bad_inputs_and_outputs_are_refused() {
        let none = ModelMetadata::default();
        for input in [vec![1, 1, 640, 640], vec![1, 3, -1, -1], vec![3, 640, 640]] {
            assert!(matches!(
                check_obb_model("m", &input, &[1, 6, 8400], &none),
                Err(ModelShapeError::Input { .. })
            ));
        }
        for output in [vec![1, 5, 8400], vec![1, 6], vec![1, 8400, 6]] {
            assert!(
                check_obb_model("m", &INPUT, &output, &none).is_err(),
                "{output:?}"
            );
        }
    }
}
