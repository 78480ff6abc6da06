//! The PLC side (DESIGN.md section 5): the Modbus register map and its encodings
//! ([`registers`], with the named addresses), its codes ([`codes`]), the command block
//! ([`commands`]), the decoder a PLC reads with ([`decode`]), the tokio-modbus TCP server
//! that serves it ([`server`]) and the frame filter in front of the codec ([`wire`]).

pub mod codes;
pub mod commands;
pub mod decode;
pub mod registers;
pub mod server;
pub mod wire;
