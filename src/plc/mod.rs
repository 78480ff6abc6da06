//! The PLC side (DESIGN.md section 5): the Modbus register map and its encodings
//! ([`registers`]), the tokio-modbus TCP server that serves it ([`server`]) and the frame
//! filter in front of the codec ([`wire`]).

pub mod registers;
pub mod server;
pub mod wire;
