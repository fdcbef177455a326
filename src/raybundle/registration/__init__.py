"""Point-set registration: closed-form similarity (Umeyama), robust similarity (RANSAC), ICP, pose evaluation."""
