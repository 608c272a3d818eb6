//! The Rerun recording (viz issue): entity paths, colour maps, blueprint, logging.
