//! Build script: makes `sqlx::migrate!()` re-embed the SQL schema whenever `migrations/` changes.

fn main() {
    println!("cargo:rerun-if-changed=migrations");
}
