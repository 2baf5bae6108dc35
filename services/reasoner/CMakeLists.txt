# reasoner service
