# protos
