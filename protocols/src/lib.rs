//! Wire formats and message types shared by the plant simulator, the controller, the bench and
//! the gateway.
