//! The PLC side (DESIGN.md section 5): the Modbus register map and its encodings
//! ([`registers`]) and the tokio-modbus TCP server that serves it ([`server`]).

pub mod registers;
pub mod server;
