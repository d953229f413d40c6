# A constant learning rate (no _target_: no scheduler is built).
{}
