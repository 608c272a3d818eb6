//! The sim (sim issue): procedural mugs and racks, scenes, demos, clouds, the success oracle.
