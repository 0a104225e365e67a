//! TensorBoard event files beside `metrics.jsonl`: every update's scalars (training and test
//! return, losses, fps, policy lag, demos table size, phase times) and the BC-only
//! evaluation, so `tensorboard --logdir runs/` shows a run, or a sweep's runs grouped by
//! config, without a converter. Both modes write them (the learner role and
//! `train --serial`), through [`EventWriter::write_event`].
//!
//! The format, written here without TensorFlow: a file of TFRecords (`u64` length, its
//! masked CRC-32C, the bytes, their masked CRC-32C; little-endian), each an `Event` protobuf
//! (`wall_time` 1, `step` 2, `file_version` 3, `summary` 5), the first carrying
//! `file_version = "brain.Event:2"`, the rest a `Summary` of `simple_value` scalars. The step
//! of a row is its frame count, the x axis the paper plots against. A process writes its own
//! file (`events.out.tfevents.<unix seconds>.<host>.<pid>.headstart`); a resumed run adds a
//! file whose first steps repeat those past its checkpoint, which TensorBoard shows as
//! overlapping points.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message;

use crate::service::LearnerEvent;

#[derive(Clone, PartialEq, prost::Message)]
struct Event {
    #[prost(double, tag = "1")]
    wall_time: f64,
    #[prost(int64, tag = "2")]
    step: i64,
    #[prost(string, optional, tag = "3")]
    file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    summary: Option<Summary>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct Summary {
    #[prost(message, repeated, tag = "1")]
    value: Vec<SummaryValue>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct SummaryValue {
    #[prost(string, tag = "1")]
    tag: String,
    #[prost(float, optional, tag = "2")]
    simple_value: Option<f32>,
}

/// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), as TFRecord frames use.
fn crc32c(bytes: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut table = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut crc = i as u32;
            let mut bit = 0;
            while bit < 8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0x82F6_3B78
                } else {
                    crc >> 1
                };
                bit += 1;
            }
            table[i] = crc;
            i += 1;
        }
        table
    };
    !bytes.iter().fold(!0u32, |crc, &b| {
        TABLE[((crc ^ u32::from(b)) & 0xff) as usize] ^ (crc >> 8)
    })
}

/// TFRecord's masked CRC: rotated right by 15, plus a constant.
fn masked_crc(bytes: &[u8]) -> u32 {
    let crc = crc32c(bytes);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One run's event file, open for appending.
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl EventWriter {
    /// A new event file in `dir`, headed by its file-version record.
    pub fn create(dir: &Path) -> std::io::Result<Self> {
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|h| h.trim().to_owned())
            .unwrap_or_else(|_| "host".into());
        let wall = now();
        let name = format!(
            "events.out.tfevents.{}.{host}.{}.headstart",
            wall as u64,
            std::process::id()
        );
        let path = dir.join(name);
        let mut writer = Self {
            out: BufWriter::new(File::create(&path)?),
            path,
        };
        writer.record(&Event {
            wall_time: wall,
            step: 0,
            file_version: Some("brain.Event:2".into()),
            summary: None,
        })?;
        writer.out.flush()?;
        Ok(writer)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn record(&mut self, event: &Event) -> std::io::Result<()> {
        let data = event.encode_to_vec();
        let len = (data.len() as u64).to_le_bytes();
        self.out.write_all(&len)?;
        self.out.write_all(&masked_crc(&len).to_le_bytes())?;
        self.out.write_all(&data)?;
        self.out.write_all(&masked_crc(&data).to_le_bytes())
    }

    /// `scalars` at `step` as one event (non-finite values are left out: TensorBoard would
    /// draw them as gaps anyway), flushed.
    pub fn write_scalars(&mut self, step: u64, scalars: &[(&str, f64)]) -> std::io::Result<()> {
        let value = scalars
            .iter()
            .filter(|(_, v)| v.is_finite())
            .map(|(tag, v)| SummaryValue {
                tag: (*tag).to_owned(),
                simple_value: Some(*v as f32),
            })
            .collect();
        self.record(&Event {
            wall_time: now(),
            step: step as i64,
            file_version: None,
            summary: Some(Summary { value }),
        })?;
        self.out.flush()
    }

    /// The scalars of a `metrics.jsonl` event: an update's row, or the BC-only evaluation
    /// (at step 0); other events have none.
    pub fn write_event(&mut self, event: &LearnerEvent) -> std::io::Result<()> {
        match event {
            LearnerEvent::Update(row) => {
                let mut scalars = vec![
                    ("loss/policy", row.policy_loss),
                    ("loss/value", row.value_loss),
                    ("loss/entropy", row.entropy),
                    ("loss/approx_kl", row.approx_kl),
                    ("loss/clipfrac", row.clipfrac),
                    ("perf/fps", row.fps),
                    ("perf/policy_lag_avg", row.policy_lag_avg),
                    ("perf/phase_ms_rollout_wait", row.phase_ms.rollout_wait),
                    ("perf/phase_ms_ppo", row.phase_ms.ppo),
                    ("perf/phase_ms_bc", row.phase_ms.bc),
                    ("demos/rows", row.demo_rows as f64),
                    ("train/episodes_total", row.episodes_total as f64),
                    ("train/levels_solved", row.levels_solved as f64),
                ];
                for (tag, value) in [
                    ("train/return_mean100", row.return_mean100),
                    ("train/success_rate100", row.success_rate100),
                    ("test/return", row.test_return),
                    ("test/success", row.test_success),
                    ("loss/bc", row.bc_loss),
                    ("loss/explained_variance", row.explained_variance),
                    ("loss/behaviour_kl", row.behaviour_kl),
                    ("train/intrinsic_mean", row.intrinsic_mean),
                ] {
                    if let Some(value) = value {
                        scalars.push((tag, value));
                    }
                }
                self.write_scalars(row.frames, &scalars)
            }
            LearnerEvent::PretrainEval(row) => {
                let scalars: Vec<(&str, f64)> = [
                    ("pretrain_eval/return", "pretrain_eval_return"),
                    ("pretrain_eval/success", "pretrain_eval_success"),
                    ("pretrain_eval/test_return", "pretrain_eval_test_return"),
                    ("pretrain_eval/test_success", "pretrain_eval_test_success"),
                ]
                .into_iter()
                .filter_map(|(tag, key)| Some((tag, row.get(key)?.as_f64()?)))
                .collect();
                self.write_scalars(0, &scalars)
            }
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        // RFC 3720's CRC-32C check: "123456789" -> 0xE3069283.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }
}
