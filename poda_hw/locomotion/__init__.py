"""Walking: gait timing (eq. 7–9), steps from key leg positions, footholds (eq. 10–11), the body path,
PODA's dynamics (eq. 12–15) and the engine that puts them together frame by frame."""
