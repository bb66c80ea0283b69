// placeholder so the workspace parses; the motion helper replaces it
fn main() {}
