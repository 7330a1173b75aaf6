//! Vehicle records, their event signals, rejected events and simulator truth: batched idempotent
//! inserts and the queries the API pages through.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};
use sqlx::{FromRow, QueryBuilder, Sqlite, SqliteConnection};

use super::checkpoint::{Checkpoint, write_checkpoint};
use super::{MAX_BINDS, Store, StoreError, codec, floats_from_json, floats_to_json, nan_if_null};
use crate::model::{
    EventSignals, RejectedEvent, UnknownRejectReason, VehicleRecord, VehicleTruth, WarningFlags,
    WeighResult,
};

/// How many rows of a batch were new and how many were already stored (same natural key).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct InsertCounts {
    pub inserted: u64,
    pub duplicates: u64,
}

impl InsertCounts {
    fn add(&mut self, o: InsertCounts) {
        self.inserted += o.inserted;
        self.duplicates += o.duplicates;
    }
}

/// Everything one ingest step produced, written in ONE transaction together with the checkpoint,
/// so that after a crash the checkpoint never points past data that is not stored.
#[derive(Debug, Clone, Copy, Default)]
pub struct IngestBatch<'a> {
    pub vehicles: &'a [(VehicleRecord, Option<EventSignals>)],
    pub rejected: &'a [RejectedEvent],
    pub truths: &'a [VehicleTruth],
    pub checkpoint: Option<&'a Checkpoint>,
    /// The self-calibration factor of vehicles of this batch, by natural key `(lane, time_ns)`:
    /// set on the rows this batch inserts (a duplicate keeps the factor of its first copy).
    pub selfcal_factors: &'a [(u8, i64, f64)],
}

/// Counts per table of an [`IngestBatch`].
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct BatchCounts {
    pub vehicles: InsertCounts,
    pub rejected: InsertCounts,
    pub truths: InsertCounts,
    /// The lane of each vehicle really inserted (not a duplicate), for honest counters.
    #[serde(skip)]
    pub inserted_lanes: Vec<u8>,
    /// The reason of each rejected event really inserted.
    #[serde(skip)]
    pub inserted_reasons: Vec<String>,
}

/// A stored vehicle: its row id and the record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleRow {
    pub id: i64,
    #[serde(flatten)]
    pub record: VehicleRecord,
    /// The self-calibration factor in force when it was weighed (reported weights are the
    /// strain weights divided by it); `None`: no self-calibration.
    #[serde(default)]
    pub selfcal_factor: Option<f64>,
}

/// Keyset-paging position: the (time_ns, lane) of the last row of the previous page.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Cursor {
    pub time_ns: i64,
    pub lane: u8,
}

impl Cursor {
    /// The opaque token form, `"<time_ns>:<lane>"`.
    pub fn encode(&self) -> String {
        format!("{}:{}", self.time_ns, self.lane)
    }

    /// Parses a token made by [`Cursor::encode`].
    pub fn decode(s: &str) -> Result<Cursor, StoreError> {
        let bad = || StoreError::BadCursor(s.to_string());
        let (t, l) = s.split_once(':').ok_or_else(bad)?;
        Ok(Cursor {
            time_ns: t.parse().map_err(|_| bad())?,
            lane: l.parse().map_err(|_| bad())?,
        })
    }
}

/// Filters and paging for [`Store::list_vehicles`]. Every filter is optional.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VehicleQuery {
    /// Inclusive lower bound of `time_ns`.
    pub from_ns: Option<i64>,
    /// Exclusive upper bound of `time_ns`.
    pub to_ns: Option<i64>,
    pub lane: Option<u8>,
    pub class: Option<String>,
    /// Strain B-WIM gross weight window, N (inclusive).
    pub min_gvw_n: Option<f64>,
    pub max_gvw_n: Option<f64>,
    /// Continue after this position (exclusive).
    pub after: Option<Cursor>,
    /// Page size; 0 means the default (100); capped at 1,000.
    pub limit: u32,
    /// Newest first instead of oldest first.
    pub descending: bool,
}

/// One page of results; `next` is the cursor to pass for the following page, `None` at the end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Page<T> {
    pub items: Vec<T>,
    pub next: Option<Cursor>,
}

/// Number of vehicles on one UTC day.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, FromRow)]
pub struct DayCount {
    /// `YYYY-MM-DD` (UTC).
    pub day: String,
    pub count: i64,
}

pub(super) const VEHICLE_COLUMNS: &str = "id, time_ns, lane, speed_mps, spacings_m, class, temperature_c, \
     strain_axle_loads_n, strain_gvw_n, strain_reduced_chi2, strain_condition_number, \
     strain_regularisation, acc_axle_loads_n, acc_gvw_n, acc_reduced_chi2, acc_condition_number, \
     acc_regularisation, free_vibration_hz, flags, truth_id, selfcal_factor";
const VEHICLE_BINDS: usize = 21;

/// A vehicle as SQLite holds it (JSON arrays as text, flags as an integer).
#[derive(FromRow)]
pub(super) struct VehicleSql {
    id: i64,
    time_ns: i64,
    lane: i64,
    speed_mps: Option<f64>,
    spacings_m: String,
    class: String,
    temperature_c: Option<f64>,
    strain_axle_loads_n: String,
    strain_gvw_n: Option<f64>,
    strain_reduced_chi2: Option<f64>,
    strain_condition_number: Option<f64>,
    strain_regularisation: Option<f64>,
    acc_axle_loads_n: Option<String>,
    acc_gvw_n: Option<f64>,
    acc_reduced_chi2: Option<f64>,
    acc_condition_number: Option<f64>,
    acc_regularisation: Option<f64>,
    free_vibration_hz: Option<f64>,
    flags: i64,
    truth_id: Option<i64>,
    selfcal_factor: Option<f64>,
}

impl VehicleSql {
    pub(super) fn into_row(self) -> Result<VehicleRow, StoreError> {
        let acceleration = match self.acc_axle_loads_n {
            Some(loads) => Some(WeighResult {
                axle_loads_n: floats_from_json(&loads)?,
                gvw_n: nan_if_null(self.acc_gvw_n),
                reduced_chi2: nan_if_null(self.acc_reduced_chi2),
                condition_number: nan_if_null(self.acc_condition_number),
                regularisation: nan_if_null(self.acc_regularisation),
            }),
            None => None,
        };
        Ok(VehicleRow {
            id: self.id,
            record: VehicleRecord {
                time_ns: self.time_ns,
                lane: u8::try_from(self.lane).unwrap_or(u8::MAX),
                speed_mps: nan_if_null(self.speed_mps),
                spacings_m: floats_from_json(&self.spacings_m)?,
                class: self.class,
                temperature_c: self.temperature_c,
                strain: WeighResult {
                    axle_loads_n: floats_from_json(&self.strain_axle_loads_n)?,
                    gvw_n: nan_if_null(self.strain_gvw_n),
                    reduced_chi2: nan_if_null(self.strain_reduced_chi2),
                    condition_number: nan_if_null(self.strain_condition_number),
                    regularisation: nan_if_null(self.strain_regularisation),
                },
                acceleration,
                free_vibration_hz: self.free_vibration_hz,
                flags: WarningFlags(self.flags as u32),
                truth_id: self.truth_id.map(|t| t as u64),
            },
            selfcal_factor: self.selfcal_factor,
        })
    }
}

/// Non-finite floats are bound as NULL (what SQLite would do with NaN anyway).
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

pub(crate) async fn insert_vehicles_in(
    conn: &mut SqliteConnection,
    rows: &[(VehicleRecord, Option<EventSignals>)],
) -> Result<InsertCounts, StoreError> {
    Ok(insert_vehicles_returning(conn, rows, &[]).await?.0)
}

/// As [`insert_vehicles_in`], with the lanes of the rows really inserted; `selfcal_factors` by
/// natural key go into the rows' `selfcal_factor` (a duplicate, not inserted, keeps its own).
async fn insert_vehicles_returning(
    conn: &mut SqliteConnection,
    rows: &[(VehicleRecord, Option<EventSignals>)],
    selfcal_factors: &[(u8, i64, f64)],
) -> Result<(InsertCounts, Vec<u8>), StoreError> {
    let mut factor: HashMap<(u8, i64), f64> = HashMap::with_capacity(selfcal_factors.len());
    for &(lane, time_ns, f) in selfcal_factors {
        factor.entry((lane, time_ns)).or_insert(f);
    }
    let mut counts = InsertCounts::default();
    let mut lanes = Vec::new();
    for chunk in rows.chunks(MAX_BINDS / VEHICLE_BINDS) {
        let mut qb: QueryBuilder<Sqlite> = QueryBuilder::new(
            "INSERT INTO vehicles (time_ns, lane, speed_mps, spacings_m, class, axle_count, \
             temperature_c, strain_axle_loads_n, strain_gvw_n, strain_reduced_chi2, \
             strain_condition_number, strain_regularisation, acc_axle_loads_n, acc_gvw_n, \
             acc_reduced_chi2, acc_condition_number, acc_regularisation, free_vibration_hz, \
             flags, truth_id, selfcal_factor) ",
        );
        qb.push_values(chunk, |mut b, (r, _)| {
            let acc = r.acceleration.as_ref();
            b.push_bind(r.time_ns)
                .push_bind(i64::from(r.lane))
                .push_bind(finite(r.speed_mps))
                .push_bind(floats_to_json(&r.spacings_m))
                .push_bind(r.class.clone())
                .push_bind(r.axle_count() as i64)
                .push_bind(r.temperature_c.and_then(finite))
                .push_bind(floats_to_json(&r.strain.axle_loads_n))
                .push_bind(finite(r.strain.gvw_n))
                .push_bind(finite(r.strain.reduced_chi2))
                .push_bind(finite(r.strain.condition_number))
                .push_bind(finite(r.strain.regularisation))
                .push_bind(acc.map(|a| floats_to_json(&a.axle_loads_n)))
                .push_bind(acc.and_then(|a| finite(a.gvw_n)))
                .push_bind(acc.and_then(|a| finite(a.reduced_chi2)))
                .push_bind(acc.and_then(|a| finite(a.condition_number)))
                .push_bind(acc.and_then(|a| finite(a.regularisation)))
                .push_bind(r.free_vibration_hz.and_then(finite))
                .push_bind(i64::from(r.flags.0))
                .push_bind(r.truth_id.map(|t| t as i64))
                .push_bind(factor.get(&(r.lane, r.time_ns)).copied().and_then(finite));
        });
        qb.push(" ON CONFLICT DO NOTHING RETURNING id, lane, time_ns");
        let inserted: Vec<(i64, i64, i64)> = qb.build_query_as().fetch_all(&mut *conn).await?;
        lanes.extend(
            inserted
                .iter()
                .map(|(_, l, _)| u8::try_from(*l).unwrap_or(u8::MAX)),
        );
        counts.add(InsertCounts {
            inserted: inserted.len() as u64,
            duplicates: (chunk.len() - inserted.len()) as u64,
        });

        // Signals of the rows that were really inserted (the first occurrence of each key).
        let mut first: HashMap<(i64, i64), usize> = HashMap::with_capacity(chunk.len());
        for (i, (r, _)) in chunk.iter().enumerate() {
            first.entry((i64::from(r.lane), r.time_ns)).or_insert(i);
        }
        let blobs: Vec<(i64, Vec<u8>)> = inserted
            .iter()
            .filter_map(|(id, lane, t)| {
                let i = *first.get(&(*lane, *t))?;
                chunk[i].1.as_ref().map(|s| (*id, codec::encode_signals(s)))
            })
            .collect();
        for part in blobs.chunks(256) {
            let mut qb: QueryBuilder<Sqlite> =
                QueryBuilder::new("INSERT INTO event_signals (vehicle_id, format, data) ");
            qb.push_values(part, |mut b, (id, blob)| {
                b.push_bind(*id)
                    .push_bind(codec::SIGNALS_FORMAT)
                    .push_bind(blob.clone());
            });
            qb.build().execute(&mut *conn).await?;
        }
    }
    Ok((counts, lanes))
}

pub(crate) async fn insert_rejected_in(
    conn: &mut SqliteConnection,
    rows: &[RejectedEvent],
) -> Result<InsertCounts, StoreError> {
    Ok(insert_rejected_returning(conn, rows).await?.0)
}

/// As [`insert_rejected_in`], with the reasons of the rows really inserted.
async fn insert_rejected_returning(
    conn: &mut SqliteConnection,
    rows: &[RejectedEvent],
) -> Result<(InsertCounts, Vec<String>), StoreError> {
    let mut counts = InsertCounts::default();
    let mut reasons = Vec::new();
    for chunk in rows.chunks(MAX_BINDS / 5) {
        let mut qb: QueryBuilder<Sqlite> = QueryBuilder::new(
            "INSERT INTO rejected_events (start_ns, end_ns, lane, reason, detail) ",
        );
        qb.push_values(chunk, |mut b, r| {
            b.push_bind(r.start_ns)
                .push_bind(r.end_ns)
                .push_bind(r.lane.map(i64::from))
                .push_bind(r.reason.as_str())
                .push_bind(r.detail.clone());
        });
        qb.push(" ON CONFLICT DO NOTHING RETURNING reason");
        let done: Vec<(String,)> = qb.build_query_as().fetch_all(&mut *conn).await?;
        counts.add(InsertCounts {
            inserted: done.len() as u64,
            duplicates: (chunk.len() - done.len()) as u64,
        });
        reasons.extend(done.into_iter().map(|(r,)| r));
    }
    Ok((counts, reasons))
}

pub(crate) async fn insert_truths_in(
    conn: &mut SqliteConnection,
    rows: &[VehicleTruth],
) -> Result<InsertCounts, StoreError> {
    let mut counts = InsertCounts::default();
    for chunk in rows.chunks(MAX_BINDS / 11) {
        let mut qb: QueryBuilder<Sqlite> = QueryBuilder::new(
            "INSERT INTO truth_vehicles (truth_id, arrival_ns, lane, speed_mps, kind, class, \
             axle_loads_n, spacings_m, gvw_n, temperature_c, stiffness_factor) ",
        );
        qb.push_values(chunk, |mut b, t| {
            let kind = serde_json::to_value(t.kind)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default();
            b.push_bind(t.id as i64)
                .push_bind(t.arrival_ns)
                .push_bind(i64::from(t.lane))
                .push_bind(t.speed_mps)
                .push_bind(kind)
                .push_bind(t.class.clone())
                .push_bind(floats_to_json(&t.axle_loads_n))
                .push_bind(floats_to_json(&t.spacings_m))
                .push_bind(t.gvw_n)
                .push_bind(t.temperature_c)
                .push_bind(t.stiffness_factor);
        });
        qb.push(" ON CONFLICT DO NOTHING");
        let done = qb.build().execute(&mut *conn).await?.rows_affected();
        counts.add(InsertCounts {
            inserted: done,
            duplicates: chunk.len() as u64 - done,
        });
    }
    Ok(counts)
}

impl Store {
    /// Stores vehicle records (and their signals, where given) in ONE transaction with multi-row
    /// inserts. A record whose (lane, time_ns) is already stored — or appears earlier in the same
    /// batch — is skipped and counted as a duplicate.
    pub async fn insert_vehicles(
        &self,
        rows: &[(VehicleRecord, Option<EventSignals>)],
    ) -> Result<InsertCounts, StoreError> {
        let mut tx = self.write_tx().await?;
        let c = insert_vehicles_in(&mut tx, rows).await?;
        tx.commit().await?;
        Ok(c)
    }

    /// Stores rejected events; (start_ns, lane) is the natural key.
    pub async fn insert_rejected(
        &self,
        rows: &[RejectedEvent],
    ) -> Result<InsertCounts, StoreError> {
        let mut tx = self.write_tx().await?;
        let c = insert_rejected_in(&mut tx, rows).await?;
        tx.commit().await?;
        Ok(c)
    }

    /// Stores simulator ground truth; (lane, arrival_ns) is the natural key.
    pub async fn insert_truths(&self, rows: &[VehicleTruth]) -> Result<InsertCounts, StoreError> {
        let mut tx = self.write_tx().await?;
        let c = insert_truths_in(&mut tx, rows).await?;
        tx.commit().await?;
        Ok(c)
    }

    /// Writes vehicles, rejects, truths and (optionally) the ingest checkpoint atomically.
    pub async fn write_batch(&self, batch: IngestBatch<'_>) -> Result<BatchCounts, StoreError> {
        let mut tx = self.write_tx().await?;
        let (vehicles, inserted_lanes) =
            insert_vehicles_returning(&mut tx, batch.vehicles, batch.selfcal_factors).await?;
        let (rejected, inserted_reasons) =
            insert_rejected_returning(&mut tx, batch.rejected).await?;
        let counts = BatchCounts {
            vehicles,
            rejected,
            truths: insert_truths_in(&mut tx, batch.truths).await?,
            inserted_lanes,
            inserted_reasons,
        };
        if let Some(cp) = batch.checkpoint {
            write_checkpoint(&mut tx, cp).await?;
        }
        tx.commit().await?;
        Ok(counts)
    }

    /// Vehicles matching `q`, ordered by (time_ns, lane), one page at a time.
    pub async fn list_vehicles(&self, q: &VehicleQuery) -> Result<Page<VehicleRow>, StoreError> {
        let limit = match q.limit {
            0 => 100,
            n => n.min(1000),
        } as i64;
        let mut qb: QueryBuilder<Sqlite> =
            QueryBuilder::new(format!("SELECT {VEHICLE_COLUMNS} FROM vehicles WHERE 1=1"));
        if let Some(v) = q.from_ns {
            qb.push(" AND time_ns >= ").push_bind(v);
        }
        if let Some(v) = q.to_ns {
            qb.push(" AND time_ns < ").push_bind(v);
        }
        if let Some(v) = q.lane {
            qb.push(" AND lane = ").push_bind(i64::from(v));
        }
        if let Some(v) = &q.class {
            qb.push(" AND class = ").push_bind(v.clone());
        }
        if let Some(v) = q.min_gvw_n {
            qb.push(" AND strain_gvw_n >= ").push_bind(v);
        }
        if let Some(v) = q.max_gvw_n {
            qb.push(" AND strain_gvw_n <= ").push_bind(v);
        }
        if let Some(c) = q.after {
            qb.push(if q.descending {
                " AND (time_ns, lane) < ("
            } else {
                " AND (time_ns, lane) > ("
            });
            qb.push_bind(c.time_ns)
                .push(", ")
                .push_bind(i64::from(c.lane))
                .push(")");
        }
        qb.push(if q.descending {
            " ORDER BY time_ns DESC, lane DESC LIMIT "
        } else {
            " ORDER BY time_ns, lane LIMIT "
        });
        // One extra row tells whether there is a next page.
        qb.push_bind(limit + 1);
        let mut rows: Vec<VehicleSql> = qb.build_query_as().fetch_all(&self.pool).await?;
        let more = rows.len() as i64 > limit;
        rows.truncate(limit as usize);
        let items = rows
            .into_iter()
            .map(VehicleSql::into_row)
            .collect::<Result<Vec<_>, _>>()?;
        let next = if more {
            items.last().map(|v| Cursor {
                time_ns: v.record.time_ns,
                lane: v.record.lane,
            })
        } else {
            None
        };
        Ok(Page { items, next })
    }

    /// One vehicle by row id, with its signals if they were stored.
    pub async fn vehicle(
        &self,
        id: i64,
    ) -> Result<Option<(VehicleRow, Option<EventSignals>)>, StoreError> {
        let row: Option<VehicleSql> = sqlx::query_as(sqlx::AssertSqlSafe(format!(
            "SELECT {VEHICLE_COLUMNS} FROM vehicles WHERE id = ?"
        )))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        let Some(row) = row else { return Ok(None) };
        let sig: Option<(i64, Vec<u8>)> =
            sqlx::query_as("SELECT format, data FROM event_signals WHERE vehicle_id = ?")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?;
        let signals = match sig {
            Some((fmt, _)) if fmt != codec::SIGNALS_FORMAT => {
                return Err(StoreError::CorruptSignals(format!("unknown format {fmt}")));
            }
            Some((_, data)) => Some(codec::decode_signals(&data)?),
            None => None,
        };
        Ok(Some((row.into_row()?, signals)))
    }

    /// One vehicle by its natural key.
    pub async fn vehicle_id_by_key(
        &self,
        lane: u8,
        time_ns: i64,
    ) -> Result<Option<i64>, StoreError> {
        let id: Option<(i64,)> =
            sqlx::query_as("SELECT id FROM vehicles WHERE lane = ? AND time_ns = ?")
                .bind(i64::from(lane))
                .bind(time_ns)
                .fetch_optional(&self.pool)
                .await?;
        Ok(id.map(|r| r.0))
    }

    /// Total number of stored vehicles.
    pub async fn vehicle_count(&self) -> Result<i64, StoreError> {
        let (n,): (i64,) = sqlx::query_as("SELECT count(*) FROM vehicles")
            .fetch_one(&self.pool)
            .await?;
        Ok(n)
    }

    /// Vehicles per UTC day within `[from_ns, to_ns)` (whole table when `None`).
    pub async fn counts_per_day(
        &self,
        from_ns: Option<i64>,
        to_ns: Option<i64>,
    ) -> Result<Vec<DayCount>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT date(time_ns / 1000000000, 'unixepoch') AS day, count(*) AS count \
             FROM vehicles WHERE time_ns >= ? AND time_ns < ? GROUP BY day ORDER BY day",
        )
        .bind(from_ns.unwrap_or(i64::MIN))
        .bind(to_ns.unwrap_or(i64::MAX))
        .fetch_all(&self.pool)
        .await?)
    }

    /// Rejected events within `[from_ns, to_ns)`, oldest first, at most `limit`.
    pub async fn rejected_events(
        &self,
        from_ns: i64,
        to_ns: i64,
        limit: u32,
    ) -> Result<Vec<RejectedEvent>, StoreError> {
        let rows: Vec<(i64, i64, Option<i64>, String, String)> = sqlx::query_as(
            "SELECT start_ns, end_ns, lane, reason, detail FROM rejected_events \
             WHERE start_ns >= ? AND start_ns < ? ORDER BY start_ns, lane LIMIT ?",
        )
        .bind(from_ns)
        .bind(to_ns)
        .bind(i64::from(limit.clamp(1, 10_000)))
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter()
            .map(|(start_ns, end_ns, lane, reason, detail)| {
                Ok(RejectedEvent {
                    start_ns,
                    end_ns,
                    lane: lane.and_then(|l| u8::try_from(l).ok()),
                    reason: reason
                        .parse()
                        .map_err(|e: UnknownRejectReason| StoreError::Corrupt(e.to_string()))?,
                    detail,
                })
            })
            .collect()
    }

    /// Number of rejected events per reason (for `/metrics`).
    pub async fn rejected_counts(&self) -> Result<Vec<(String, i64)>, StoreError> {
        Ok(sqlx::query_as(
            "SELECT reason, count(*) FROM rejected_events GROUP BY reason ORDER BY reason",
        )
        .fetch_all(&self.pool)
        .await?)
    }
}
