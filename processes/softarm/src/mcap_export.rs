//! `softarm export LOG --mcap FILE`: the samples of a recorder's log as MCAP, for Foxglove and
//! PlotJuggler.
//!
//! One channel per service (topic `softarm/marker`, ...), one schema per sample type (named by
//! its wire type name, `MarkerSample`, ..., encoding `jsonschema`), and one message per
//! recorded sample, JSON-encoded (encoding `json`) with the fields of
//! `shared/docs/wire-format.md` by name. A message's log time and publish time are the
//! sample's stamp `t_ns` (`CLOCK_MONOTONIC` ns of a real-time run, so shown near 1970 by
//! viewers that read them as Unix time; simulated ns of a lockstep run); its MCAP sequence is
//! the sample's `seq` modulo 2^32. Messages are written in the log's order (the order the
//! recorder received them); the file's index lets a viewer read them by time. Chunks are not
//! compressed. A non-finite number (`NaN`, `inf`) is JSON `null`.
//!
//! A log of `softarm simulate --log` holds ticks, not samples: it has nothing to export here
//! (use `--csv`).

use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use anyhow::{Context, bail};
use serde_json::{Value, json};
use softarm::msg::Stamped as _;
use softarm::record::LogContents;
use softarm::services::ServiceSpec;
use softarm::topics::{SampleVisitor, Topic, TopicPayload, TopicVisitor, visit_record};

/// The JSON schema of a value's shape: numbers that serialise as floats are `number`, the
/// others `integer`; arrays have their fixed length; objects list every field as required.
pub fn schema_of(v: &Value) -> Value {
    match v {
        Value::Number(n) if n.is_f64() => json!({"type": "number"}),
        Value::Number(_) => json!({"type": "integer"}),
        Value::Bool(_) => json!({"type": "boolean"}),
        Value::String(_) => json!({"type": "string"}),
        Value::Null => json!({"type": "null"}),
        Value::Array(a) => {
            let items = a.first().map_or_else(|| json!({}), schema_of);
            json!({"type": "array", "items": items, "minItems": a.len(), "maxItems": a.len()})
        }
        Value::Object(m) => {
            let properties: serde_json::Map<String, Value> =
                m.iter().map(|(k, x)| (k.clone(), schema_of(x))).collect();
            let required: Vec<&String> = m.keys().collect();
            json!({"type": "object", "properties": properties, "required": required})
        }
    }
}

/// The JSON schema of a topic's payload type, titled with its wire type name.
struct Schema;
impl TopicVisitor for Schema {
    type Output = anyhow::Result<Value>;
    fn visit<S: ServiceSpec>(self) -> Self::Output
    where
        S::Payload: TopicPayload,
    {
        let zero = serde_json::to_value(S::Payload::default())?;
        let mut schema = schema_of(&zero);
        if let Value::Object(m) = &mut schema {
            m.insert(
                "$schema".into(),
                json!("https://json-schema.org/draft/2020-12/schema"),
            );
            m.insert("title".into(), json!(S::TYPE_NAME));
            m.insert(
                "description".into(),
                json!(format!(
                    "softarm {} sample of {} (fields and units: shared/docs/wire-format.md)",
                    S::TYPE_NAME,
                    S::NAME
                )),
            );
        }
        Ok(schema)
    }
}

/// A recorded sample, JSON-encoded, with its topic and stamps.
struct Encoded {
    topic: Topic,
    seq: u64,
    t_ns: u64,
    json: Vec<u8>,
}

struct Encode;
impl SampleVisitor for Encode {
    type Output = anyhow::Result<Encoded>;
    fn sample<S: ServiceSpec>(self, topic: Topic, p: &S::Payload) -> Self::Output
    where
        S::Payload: TopicPayload,
    {
        Ok(Encoded {
            topic,
            seq: p.seq(),
            t_ns: p.t_ns(),
            json: serde_json::to_vec(p)?,
        })
    }
}

/// What [`write_mcap`] wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct McapSummary {
    /// Messages per topic.
    pub messages: BTreeMap<Topic, u64>,
}

impl McapSummary {
    /// Every message.
    pub fn total(&self) -> u64 {
        self.messages.values().sum()
    }
}

/// Writes the samples of `log` as MCAP to `out`.
pub fn write_mcap<W: Write + Seek>(out: W, log: &LogContents) -> anyhow::Result<McapSummary> {
    let mut w = mcap::Writer::new(out).context("starting the MCAP file")?;
    let mut channels: BTreeMap<Topic, u16> = BTreeMap::new();
    let mut summary = McapSummary::default();
    for r in &log.records {
        let Some(e) = visit_record(r, Encode) else {
            continue;
        };
        let e = e?;
        let channel = match channels.get(&e.topic) {
            Some(c) => *c,
            None => {
                let schema = serde_json::to_vec(&e.topic.visit(Schema)?)?;
                let schema_id = w.add_schema(e.topic.type_name(), "jsonschema", &schema)?;
                let c = w.add_channel(schema_id, e.topic.name(), "json", &BTreeMap::new())?;
                channels.insert(e.topic, c);
                c
            }
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: (e.seq & u64::from(u32::MAX)) as u32,
                log_time: e.t_ns,
                publish_time: e.t_ns,
            },
            &e.json,
        )?;
        *summary.messages.entry(e.topic).or_default() += 1;
    }
    w.finish().context("finishing the MCAP file")?;
    Ok(summary)
}

/// `softarm export LOG --mcap FILE`.
pub fn export(log: &LogContents, path: &Path) -> anyhow::Result<()> {
    if log.pipeline().is_none() {
        bail!(
            "the log holds no samples of the pipeline's services (a log of `softarm simulate` \
             holds ticks: export it with --csv)"
        );
    }
    if softarm::record::is_stdout(path) {
        bail!("--mcap needs a file (MCAP is written with seeks): `-` is not possible");
    }
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let summary = write_mcap(BufWriter::new(file), log)
        .with_context(|| format!("writing {}", path.display()))?;
    let per: Vec<String> = summary
        .messages
        .iter()
        .map(|(t, n)| format!("{t} {n}"))
        .collect();
    eprintln!(
        "wrote {} messages to {} ({})",
        summary.total(),
        path.display(),
        per.join(", ")
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use softarm::msg::{MarkerSample, PressureCommand};
    use softarm::record::Record;

    /// A recorder's log holding `records` after its pipeline settings.
    fn log_of(records: Vec<Record>) -> LogContents {
        use softarm::record::{LogWriter, PipelineHeader};
        let sc = softarm::scenario::Scenario::from_toml_str(
            crate::export::tests::TINY_SCENARIO,
            Path::new("tiny.toml"),
        )
        .expect("tiny scenario");
        let header = softarm::record::scenario_header(
            "test",
            &sc,
            softarm::sim::Sensing::Camera,
            "default",
            7,
            softarm::msg::PLANT_COORDS / 3,
        );
        let mut w = LogWriter::new(Vec::new(), header).expect("header");
        w.write(&Record::Pipeline(PipelineHeader {
            clock: "lockstep".into(),
            rate_hz: 1000.0,
            preroll_ticks: 0,
            last_tick: 10,
            duration_s: 0.01,
            run_start_ns: 0,
            prefix: "test_".into(),
        }))
        .expect("pipeline");
        for r in &records {
            w.write(r).expect("sample");
        }
        softarm::record::parse_log(w.get_ref()).expect("log")
    }

    #[test]
    fn schema_types_follow_the_payload() {
        let s = Topic::Marker.visit(Schema).expect("schema");
        assert_eq!(s["title"], "MarkerSample");
        assert_eq!(s["properties"]["seq"]["type"], "integer");
        assert_eq!(s["properties"]["position_m"]["type"], "array");
        assert_eq!(s["properties"]["position_m"]["maxItems"], 3);
        assert_eq!(s["properties"]["position_m"]["items"]["type"], "number");
        assert_eq!(s["required"].as_array().map(Vec::len), Some(8));
        let l = Topic::Latency.visit(Schema).expect("schema");
        assert_eq!(
            l["properties"]["stage_ns"]["items"]["items"]["type"],
            "integer"
        );
    }

    #[test]
    fn mcap_reads_back_with_a_channel_per_service() {
        let mut records = Vec::new();
        for i in 0..5u64 {
            records.push(Record::Marker(MarkerSample::new(
                i,
                1_000 + i * 8_000_000,
                i + 1,
                i * 8_000_000,
                [0.01 * i as f64, -0.02, 0.55],
            )));
            records.push(Record::Command(PressureCommand {
                seq: i,
                t_ns: 2_000 + i * 1_000_000,
                pressures_pa: [1e5 + i as f64, 0.0, 0.0, 0.0, 0.0, 3.25],
                ..PressureCommand::default()
            }));
        }
        let log = log_of(records);
        let mut buf = std::io::Cursor::new(Vec::new());
        let summary = write_mcap(&mut buf, &log).expect("mcap");
        assert_eq!(summary.total(), 10);
        let bytes = buf.into_inner();
        let mut seen: BTreeMap<String, Vec<(u64, Value)>> = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).expect("stream") {
            let m = m.expect("message");
            assert_eq!(m.channel.message_encoding, "json");
            let schema = m.channel.schema.as_ref().expect("schema");
            assert_eq!(schema.encoding, "jsonschema");
            let v: Value = serde_json::from_slice(&m.data).expect("json");
            assert_eq!(v["t_ns"].as_u64(), Some(m.log_time));
            seen.entry(format!("{} {}", m.channel.topic, schema.name))
                .or_default()
                .push((m.log_time, v));
        }
        let keys: Vec<&String> = seen.keys().collect();
        assert_eq!(
            keys,
            [
                "softarm/command PressureCommand",
                "softarm/marker MarkerSample"
            ]
        );
        let cmd = &seen["softarm/command PressureCommand"];
        assert_eq!(cmd.len(), 5);
        let back: PressureCommand = serde_json::from_value(cmd[3].1.clone()).expect("command");
        assert_eq!(back.pressures_pa, [1e5 + 3.0, 0.0, 0.0, 0.0, 0.0, 3.25]);
        assert_eq!(cmd[3].0, 2_000 + 3_000_000);
        let mk: MarkerSample =
            serde_json::from_value(seen["softarm/marker MarkerSample"][2].1.clone())
                .expect("marker");
        assert_eq!(mk.position_m, [0.02, -0.02, 0.55]);
    }
}
