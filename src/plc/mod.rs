//! The PLC side (DESIGN.md section 5): the Modbus register map and its encodings
//! ([`registers`]). The tokio-modbus server that serves it is not built yet.

pub mod registers;
